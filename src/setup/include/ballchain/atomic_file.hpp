// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Output files that are complete or absent: written to PATH.tmp, flushed to
// disk (fsync), then renamed over PATH, so a failure never leaves a partial
// file. Nothing but a regular file is ever replaced: a symbolic link is kept
// and its target written (atomically), a device or a pipe (/dev/null,
// /dev/stdout) is written straight, a folder or a block device is an error.

#include <cstddef>
#include <stdexcept>
#include <string>

namespace ballchain {

class FileWriteError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Writes `contents` to `path` atomically (see above). Throws FileWriteError
/// "PATH: what failed".
void write_file_atomically(const std::string& path, const std::string& contents);

/// Input files are read whole, so they must be regular files of bounded size
/// (never /dev/zero, a pipe or a folder: an unbounded read).
class FileReadError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The contents of the regular file `path`, at most `max_bytes`. Throws
/// FileReadError "PATH: cannot open WHAT" (missing, unreadable), "PATH: not
/// a regular file (a character device)" or "PATH: larger than N bytes, the
/// limit for WHAT".
std::string read_regular_file(const std::string& path, std::size_t max_bytes, const std::string& what);
/// The checks of read_regular_file without the read (for a caller that streams).
void check_regular_file(const std::string& path, std::size_t max_bytes, const std::string& what);

}  // namespace ballchain
