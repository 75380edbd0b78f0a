// SPDX-License-Identifier: BSD-3-Clause
#include "app_support.hpp"

#include "ballchain/version.hpp"

#include <glog/logging.h>

#include <exception>
#include <iostream>

namespace ballchain::app {

const char* version() { return kVersion; }

namespace {

// libceres logs through glog: uninitialised, glog prints "Logging before
// InitGoogleLogging()" and Ceres' warnings around the program's one-line
// errors. Initialised once, to stderr only (no log files in /tmp), and
// silent below FATAL.
void quiet_glog(const std::string& program) {
  if (google::IsGoogleLoggingInitialized()) return;
  FLAGS_logtostderr = true;
  FLAGS_minloglevel = google::GLOG_FATAL;
  FLAGS_stderrthreshold = google::GLOG_FATAL;
  static const std::string name = program;  // glog keeps the pointer
  google::InitGoogleLogging(name.c_str());
}

}  // namespace

int run_guarded(const std::string& program, const std::function<int()>& body) {
  try {
    return body();
  } catch (const std::exception& e) {
    std::cerr << program << ": " << e.what() << "\n";
  } catch (...) {
    std::cerr << program << ": unexpected error (not a std::exception)\n";
  }
  return kExitUsage;
}

int parse_command_line(CLI::App& app, int argc, const char* const* argv, const std::string& program,
                       const UsageDescriber& describe) {
  quiet_glog(program);
  app.set_version_flag("--version", program + " " + version(), "Print \"" + program + " VERSION\" and exit");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);  // --help, --help-all, --version
    const std::string line = describe ? describe(e) : std::string();
    if (!line.empty()) {
      std::cerr << program << ": " << line << "\n";
      return kExitUsage;
    }
    return usage_error(program, e.what());
  }
  return kContinue;
}

int usage_error(const std::string& program, const std::string& message) {
  std::cerr << program << ": " << message << " (see --help)\n";
  return kExitUsage;
}

std::optional<Setup> load_setup(const std::string& program, const std::string& path) {
  try {
    return ballchain::load_setup(path);
  } catch (const SetupError& e) {
    std::cerr << program << ": " << e.what() << "\n";
    return std::nullopt;
  }
}

}  // namespace ballchain::app
