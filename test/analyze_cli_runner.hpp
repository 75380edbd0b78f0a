// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Runs ballchain_analyze as a real process for the CLI contract tests
// (docs/design.md section 7): exit code, stdout and stderr, with temporary files
// unique to this process (ctest runs test cases as parallel processes).

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>

namespace ballchain::testing {

struct CliRun {
  int code = -1;
  std::string out, err;
};

/// A path in the test's temporary directory, unique to this process.
inline std::string temp_path(const std::string& name) {
  return ::testing::TempDir() + "ballchain_cli_" + std::to_string(getpid()) + "_" + name;
}

inline std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

/// `ballchain_analyze ARGS` through the shell (ARGS may redirect stdin).
inline CliRun run_analyze(const std::string& args) {
  static int counter = 0;
  const std::string base = temp_path("run" + std::to_string(counter++));
  const std::string command =
      std::string(BALLCHAIN_ANALYZE_EXE) + " " + args + " > " + base + ".out 2> " + base + ".err";
  const int status = std::system(command.c_str());
  CliRun r;
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = slurp(base + ".out");
  r.err = slurp(base + ".err");
  std::remove((base + ".out").c_str());
  std::remove((base + ".err").c_str());
  return r;
}

}  // namespace ballchain::testing
