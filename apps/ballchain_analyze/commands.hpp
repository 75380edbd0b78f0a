#pragma once
// Subcommands of ballchain_analyze. Each add_*_command registers its options
// on `app` and, when chosen, sets `run` to the work it does; run returns the
// process exit code (docs/design.md section 7: 2 bad usage or input, 1 runtime).

#include <CLI/CLI.hpp>
#include <functional>
#include <stdexcept>
#include <string>

#include "ballchain/setup.hpp"
#include "output.hpp"

namespace ballchain::analyze {

using Runner = std::function<int()>;

/// Options every subcommand has.
struct CommonOptions {
  std::string setup_path;
  bool csv = false;
};

/// Adds --setup and --csv to a subcommand.
void add_common_options(CLI::App& sub, CommonOptions& common);

/// Bad input (exit 2), printed as "ballchain_analyze: what".
class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
  /// "PATH: what", for a problem in the file at PATH.
  InputError(const std::string& path, const std::string& what) : std::runtime_error(path + ": " + what) {}
};

/// A subcommand's work once its setup is loaded: reads its input, writes
/// its records to `out`, returns the exit code.
using Work = std::function<int(Setup& setup, RecordWriter& out)>;

/// When `sub` is chosen, sets `run` to: load common.setup_path (a bad file:
/// one line, exit 2), then work(setup, records on stdout, --csv or JSON
/// lines). Errors are one line: InputError, SetupError and FieldCsvError exit
/// 2, any other exception 1. `common` must live as long as `work` (both in
/// the subcommand's options).
void set_work(CLI::App& sub, Runner& run, const CommonOptions& common, Work work);

void add_field_command(CLI::App& app, Runner& run);
void add_estimate_command(CLI::App& app, Runner& run);
void add_observability_command(CLI::App& app, Runner& run);
void add_sensitivity_command(CLI::App& app, Runner& run);
void add_experiment_command(CLI::App& app, Runner& run);
void add_tare_command(CLI::App& app, Runner& run);
void add_calibrate_command(CLI::App& app, Runner& run);
void add_settings_command(CLI::App& app, Runner& run);

}  // namespace ballchain::analyze
