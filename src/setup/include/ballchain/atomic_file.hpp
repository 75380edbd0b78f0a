#pragma once
// Output files that are complete or absent: written to PATH.tmp, flushed,
// then renamed over PATH, so a failure never leaves a partial file.

#include <stdexcept>
#include <string>

namespace ballchain {

class FileWriteError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Writes `contents` to `path` atomically. Throws FileWriteError
/// "PATH: what failed".
void write_file_atomically(const std::string& path, const std::string& contents);

}  // namespace ballchain
