// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Child processes for the end-to-end tests: fork/exec with stdout on a pipe
// (read line by line) and stderr to a file.
#include <sys/types.h>

#include <string>
#include <vector>

namespace ballchain::test {

class Process {
 public:
  Process(const std::vector<std::string>& argv, const std::string& stderr_path);
  ~Process();
  Process(const Process&) = delete;
  Process& operator=(const Process&) = delete;
  /// Next line of stdout (without the newline), "" on timeout or EOF.
  std::string read_line(int timeout_ms);
  void signal(int sig);
  /// Waits for the exit; returns the exit code, 128 + signal, or -1 on timeout.
  int wait(int timeout_ms);
  pid_t pid() const { return pid_; }

 private:
  pid_t pid_ = -1;
  int stdout_fd_ = -1;
  std::string buffer_;
  bool exited_ = false;
  int code_ = -1;
};

std::string read_file(const std::string& path);
/// A fresh temporary directory.
std::string make_temp_dir();

}  // namespace ballchain::test
