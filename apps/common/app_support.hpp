// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// What every ballchain program's main() shares, so they all behave alike
// (docs/design.md section 7): exit code 2 and one line "PROGRAM: what" for
// bad usage or a bad setup file, 1 for a runtime failure, and --version.

#include <CLI/CLI.hpp>
#include <functional>
#include <optional>
#include <string>

#include "ballchain/setup.hpp"

namespace ballchain::app {

inline constexpr int kExitOk = 0;
inline constexpr int kExitRuntime = 1;  ///< the input was fine, running failed
inline constexpr int kExitUsage = 2;    ///< bad arguments, setup or input
/// parse_command_line(): the program goes on.
inline constexpr int kContinue = -1;

/// The CMake project version, e.g. "0.1.0".
const char* version();

/// The line after "PROGRAM: " for a parse error; empty: the default,
/// "what (see --help)".
using UsageDescriber = std::function<std::string(const CLI::ParseError&)>;

/// Adds --version ("PROGRAM VERSION", exit 0; it works without the required
/// options) and parses. Also initialises glog (libceres logs through it) once,
/// silenced below FATAL and never to files, so only the program's own lines
/// reach stderr. Returns kContinue, or the exit code: 0 after --help
/// or --version, kExitUsage after a usage error (printed as one line).
int parse_command_line(CLI::App& app, int argc, const char* const* argv, const std::string& program,
                       const UsageDescriber& describe = {});

/// Prints "PROGRAM: message (see --help)"; returns kExitUsage. For checks
/// CLI11 cannot express.
int usage_error(const std::string& program, const std::string& message);

/// Runs the program's body: an exception that escapes it (a bug, or an
/// input no check foresaw) ends the program as every other error does, one
/// line "PROGRAM: what" and kExitUsage, never an abort.
int run_guarded(const std::string& program, const std::function<int()>& body);

/// Loads a setup file; on a SetupError prints "PROGRAM: what" (the error
/// names the file and the field) and returns nothing: exit kExitUsage.
std::optional<Setup> load_setup(const std::string& program, const std::string& path);

}  // namespace ballchain::app
