// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The page's files (index.html, view.js, style.css, three.js' modules):
// where they are, in a build tree as in an install, and reading them.

#include <string>

#include "http_server.hpp"

namespace ballchain::view {

/// $BALLCHAIN_VIEW_DIR when set; else share/ballchain/view beside this
/// executable's bin/ (a relocated install); else the configured install
/// prefix's; else the build tree's staged copy. Throws std::runtime_error
/// naming where it looked.
std::string find_web_dir();

/// Every regular file directly in `dir` as "/name", with its content type.
/// Throws std::runtime_error when the folder has no index.html.
WebFiles load_web_files(const std::string& dir);

}  // namespace ballchain::view
