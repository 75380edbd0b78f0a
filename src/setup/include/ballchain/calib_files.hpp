// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The setup files that ship with ballchain (calib/: the paper's Config I and
// II), wherever ballchain is: `load_setup(calib_file("paper_config_I.yaml"))`
// works from an installed package as from the source tree.

#include <string>

namespace ballchain {

namespace detail {
/// $BALLCHAIN_CALIB_DIR when set; else `package_dir` (when given and a
/// directory); else the install prefix's share/ballchain/calib; else the
/// source tree's calib/. Throws std::runtime_error naming where it looked.
std::string find_calib_dir(const char* package_dir);
}  // namespace detail

/// The folder of the shipped setup files. A program built against the
/// installed package (CMake or pkg-config) gets BALLCHAIN_PACKAGE_CALIB_DIR
/// defined to the package's share/ballchain/calib, so a relocated install
/// is found too.
inline std::string calib_dir() {
#ifdef BALLCHAIN_PACKAGE_CALIB_DIR
  return detail::find_calib_dir(BALLCHAIN_PACKAGE_CALIB_DIR);
#else
  return detail::find_calib_dir(nullptr);
#endif
}
/// calib_dir() + "/" + file_name.
inline std::string calib_file(const std::string& file_name) { return calib_dir() + "/" + file_name; }

}  // namespace ballchain
