#pragma once
// Subcommands of ballchain_analyze. Each add_*_command registers its options
// on `app` and, when chosen, sets `run` to the work it does; run returns the
// process exit code (docs/design.md section 7: 2 bad usage or input, 1 runtime).

#include <CLI/CLI.hpp>
#include <functional>
#include <string>

namespace ballchain::analyze {

using Runner = std::function<int()>;

/// Options every subcommand has.
struct CommonOptions {
  std::string setup_path;
  bool csv = false;
};

/// Adds --setup and --csv to a subcommand.
void add_common_options(CLI::App& sub, CommonOptions& common);

void add_field_command(CLI::App& app, Runner& run);
void add_estimate_command(CLI::App& app, Runner& run);
void add_observability_command(CLI::App& app, Runner& run);
void add_sensitivity_command(CLI::App& app, Runner& run);
void add_experiment_command(CLI::App& app, Runner& run);
void add_tare_command(CLI::App& app, Runner& run);
void add_calibrate_command(CLI::App& app, Runner& run);
void add_settings_command(CLI::App& app, Runner& run);

}  // namespace ballchain::analyze
