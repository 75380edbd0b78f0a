// SPDX-License-Identifier: BSD-3-Clause
#include "ballchain/calib_files.hpp"

#include <sys/stat.h>

#include <cstdlib>
#include <stdexcept>

namespace ballchain::detail {
namespace {

bool is_directory(const char* path) {
  struct stat st {};
  return ::stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

}  // namespace

std::string find_calib_dir(const char* package_dir) {
  const char* env = std::getenv("BALLCHAIN_CALIB_DIR");
  if (env != nullptr && *env != '\0') {
    if (!is_directory(env)) throw std::runtime_error(std::string("BALLCHAIN_CALIB_DIR: not a directory: ") + env);
    return env;
  }
  if (package_dir != nullptr && is_directory(package_dir)) return package_dir;
  for (const char* dir : {BALLCHAIN_INSTALLED_CALIB_DIR, BALLCHAIN_SOURCE_CALIB_DIR}) {
    if (is_directory(dir)) return dir;
  }
  throw std::runtime_error(std::string("no ballchain setup files: set BALLCHAIN_CALIB_DIR (looked in ") +
                           (package_dir != nullptr ? std::string(package_dir) + ", " : std::string()) +
                           BALLCHAIN_INSTALLED_CALIB_DIR + " and " + BALLCHAIN_SOURCE_CALIB_DIR + ")");
}

}  // namespace ballchain::detail
