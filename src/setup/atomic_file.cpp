// SPDX-License-Identifier: BSD-3-Clause
#include "ballchain/atomic_file.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstring>

namespace ballchain {
namespace {

[[noreturn]] void fail(const std::string& path, const std::string& what, int error_number = 0) {
  throw FileWriteError(path + ": " + what + (error_number != 0 ? std::string(" (") + std::strerror(error_number) + ")"
                                                                : std::string()));
}

std::string folder_of(const std::string& path) {
  const std::size_t slash = path.find_last_of('/');
  if (slash == std::string::npos) return ".";
  return slash == 0 ? "/" : path.substr(0, slash);
}

/// Follows symbolic links (also dangling ones) to the path they end at, so
/// a link is kept and what it points to is written.
std::string final_target(const std::string& path) {
  std::string p = path;
  for (int hops = 0; hops < 40; ++hops) {  // 40: the kernel's own limit (ELOOP)
    struct stat st {};
    if (::lstat(p.c_str(), &st) != 0 || !S_ISLNK(st.st_mode)) return p;
    char buf[4096];
    const ssize_t n = ::readlink(p.c_str(), buf, sizeof buf - 1);
    if (n < 0) fail(path, "cannot read the symbolic link", errno);
    const std::string target(buf, static_cast<std::size_t>(n));
    p = target.front() == '/' ? target : folder_of(p) + "/" + target;
  }
  fail(path, "too many levels of symbolic links");
}

void write_all(int fd, const std::string& contents, const std::string& path) {
  const char* data = contents.data();
  std::size_t left = contents.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, data, left);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) fail(path, "write failed", n < 0 ? errno : 0);
    data += n;
    left -= static_cast<std::size_t>(n);
  }
}

/// A device (/dev/null, a terminal, a pipe behind /dev/stdout) is written
/// as it is: replacing it by a file would destroy it.
void write_straight(const std::string& path, const std::string& contents) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CLOEXEC);
  if (fd < 0) fail(path, "cannot write", errno);
  try {
    write_all(fd, contents, path);
  } catch (...) {
    ::close(fd);
    throw;
  }
  if (::close(fd) != 0) fail(path, "write failed", errno);
}

}  // namespace

void write_file_atomically(const std::string& path, const std::string& contents) {
  if (path.empty()) throw FileWriteError("(empty path): no file name given");
  // What the path ends at, as the kernel follows it (also /dev/stdout's
  // magic link to a pipe, which has no name to resolve).
  struct stat st {};
  const bool exists = ::stat(path.c_str(), &st) == 0;
  if (exists && S_ISDIR(st.st_mode)) fail(path, "is a folder, not a file");
  if (exists && S_ISBLK(st.st_mode)) fail(path, "is a block device; refusing to write over it");
  if (exists && !S_ISREG(st.st_mode)) {
    write_straight(path, contents);
    return;
  }
  const std::string target = final_target(path);
  const std::string tmp = target + ".tmp";
  // O_EXCL: never follow or reuse something else at PATH.tmp; a regular file
  // there is a leftover of an interrupted write and is replaced.
  int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
  if (fd < 0 && errno == EEXIST) {
    struct stat old {};
    if (::lstat(tmp.c_str(), &old) == 0 && S_ISREG(old.st_mode) && ::unlink(tmp.c_str()) == 0) {
      fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    } else {
      errno = EEXIST;
    }
  }
  if (fd < 0) fail(path, "cannot write " + tmp + " (is the folder there and writable?)", errno);
  try {
    write_all(fd, contents, path);
    // The replaced file's permissions carry over to the new one.
    if (exists && ::fchmod(fd, st.st_mode & 07777) != 0) fail(path, "cannot set the permissions", errno);
    // On disk before the rename: a crash leaves the old file or the new one.
    if (::fsync(fd) != 0) fail(path, "write failed", errno);
  } catch (...) {
    ::close(fd);
    ::unlink(tmp.c_str());
    throw;
  }
  if (::close(fd) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    fail(path, "write failed", e);
  }
  if (::rename(tmp.c_str(), target.c_str()) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    fail(path, "cannot replace the file", e);
  }
  // The rename itself on disk too.
  const int dir = ::open(folder_of(target).c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir >= 0) {
    (void)::fsync(dir);
    ::close(dir);
  }
}

namespace {

FileReadError too_large(const std::string& path, std::size_t max_bytes, const std::string& what) {
  return FileReadError(path + ": larger than " + std::to_string(max_bytes) + " bytes, the limit for " + what);
}

/// Opens `path` for reading when it is a regular file no larger than max_bytes.
int open_regular_file(const std::string& path, std::size_t max_bytes, const std::string& what, struct stat* st) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);  // a FIFO must not block the open
  if (fd < 0) throw FileReadError(path + ": cannot open " + what);
  if (::fstat(fd, st) != 0 || !S_ISREG(st->st_mode)) {
    ::close(fd);
    const char* kind = S_ISDIR(st->st_mode) ? "a folder" : S_ISCHR(st->st_mode) ? "a character device"
                       : S_ISFIFO(st->st_mode) ? "a pipe" : "not a plain file";
    throw FileReadError(path + ": not a regular file (" + std::string(kind) + ")");
  }
  if (static_cast<std::uint64_t>(st->st_size) > max_bytes) {
    ::close(fd);
    throw too_large(path, max_bytes, what);
  }
  return fd;
}

}  // namespace

void check_regular_file(const std::string& path, std::size_t max_bytes, const std::string& what) {
  struct stat st {};
  ::close(open_regular_file(path, max_bytes, what, &st));
}

std::string read_regular_file(const std::string& path, std::size_t max_bytes, const std::string& what) {
  struct stat st {};
  const int fd = open_regular_file(path, max_bytes, what, &st);
  std::string contents;
  contents.reserve(static_cast<std::size_t>(st.st_size));
  char buf[65536];
  for (;;) {  // bounded again while reading: the file may grow
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const int e = errno;
      ::close(fd);
      throw FileReadError(path + ": cannot read " + what + " (" + std::strerror(e) + ")");
    }
    if (n == 0) break;
    if (contents.size() + static_cast<std::size_t>(n) > max_bytes) {
      ::close(fd);
      throw too_large(path, max_bytes, what);
    }
    contents.append(buf, static_cast<std::size_t>(n));
  }
  ::close(fd);
  return contents;
}

}  // namespace ballchain
