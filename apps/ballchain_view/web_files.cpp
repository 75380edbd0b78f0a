// SPDX-License-Identifier: BSD-3-Clause
#include "web_files.hpp"

#include <dirent.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <vector>

namespace ballchain::view {
namespace {

bool has_index(const std::string& dir) {
  struct stat st {};
  return ::stat((dir + "/index.html").c_str(), &st) == 0 && S_ISREG(st.st_mode);
}

// <prefix>/share/ballchain/view for the prefix this executable runs from
// (its folder's parent), so a copied or relocated install finds its page.
std::string beside_executable() {
  std::vector<char> path(4096);
  const ssize_t n = ::readlink("/proc/self/exe", path.data(), path.size() - 1);
  if (n <= 0) return {};
  std::string exe(path.data(), static_cast<std::size_t>(n));
  for (int up = 0; up < 2; ++up) {  // .../bin/ballchain_view -> ...
    const std::size_t slash = exe.rfind('/');
    if (slash == std::string::npos) return {};
    exe.resize(slash);
  }
  return exe + "/" BALLCHAIN_VIEW_INSTALL_SUBDIR;
}

std::string content_type(const std::string& name) {
  const std::string ext = name.substr(name.rfind('.') + 1);
  if (ext == "html") return "text/html; charset=utf-8";
  if (ext == "js" || ext == "mjs") return "text/javascript; charset=utf-8";
  if (ext == "css") return "text/css; charset=utf-8";
  if (ext == "json") return "application/json";
  if (ext == "png") return "image/png";
  if (ext == "svg") return "image/svg+xml";
  return "text/plain; charset=utf-8";
}

}  // namespace

std::string find_web_dir() {
  const char* env = std::getenv("BALLCHAIN_VIEW_DIR");
  if (env != nullptr && *env != '\0') {
    if (!has_index(env)) throw std::runtime_error(std::string("BALLCHAIN_VIEW_DIR: no index.html in ") + env);
    return env;
  }
  const std::string candidates[] = {beside_executable(), BALLCHAIN_INSTALLED_VIEW_DIR, BALLCHAIN_BUILD_TREE_VIEW_DIR};
  for (const std::string& dir : candidates) {
    if (!dir.empty() && has_index(dir)) return dir;
  }
  throw std::runtime_error("the page's files are missing: set BALLCHAIN_VIEW_DIR (looked in " + candidates[0] +
                           ", " + candidates[1] + " and " + candidates[2] + ")");
}

WebFiles load_web_files(const std::string& dir) {
  WebFiles files;
  DIR* d = ::opendir(dir.c_str());
  if (d == nullptr) throw std::runtime_error(dir + ": cannot open the page's folder");
  while (const dirent* entry = ::readdir(d)) {
    const std::string name = entry->d_name;
    struct stat st {};
    if (name.empty() || name[0] == '.' || ::stat((dir + "/" + name).c_str(), &st) != 0 || !S_ISREG(st.st_mode)) {
      continue;
    }
    std::ifstream in(dir + "/" + name, std::ios::binary);
    std::ostringstream body;
    body << in.rdbuf();
    files["/" + name] = web_file(content_type(name), body.str());
  }
  ::closedir(d);
  if (files.count("/index.html") == 0) throw std::runtime_error(dir + ": no index.html");
  return files;
}

}  // namespace ballchain::view
