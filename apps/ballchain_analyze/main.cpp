// SPDX-License-Identifier: BSD-3-Clause
// ballchain_analyze: the model, the estimator, the paper's analyses and
// calibration from the command line. Contract: docs/design.md section 7.

#include <CLI/CLI.hpp>
#include <string>

#include "app_support.hpp"
#include "commands.hpp"

namespace {

// CLI11 reports an unknown first word as a missing subcommand; name it.
std::string describe_unknown_subcommand(const CLI::App& app, int argc, char** argv) {
  std::string known;
  bool first_word_known = false;
  for (const CLI::App* sub : app.get_subcommands({})) {
    known += (known.empty() ? "" : ", ") + sub->get_name();
    first_word_known |= argc > 1 && sub->get_name() == argv[1];
  }
  if (argc > 1 && argv[1][0] != '-' && !first_word_known) {
    return std::string("unknown subcommand '") + argv[1] + "' (one of: " + known + ")";
  }
  return "";  // the default line
}

}  // namespace

namespace {

int run(int argc, char** argv) {
  using namespace ballchain::analyze;
  CLI::App app{"ballchain_analyze: shape sensing of ball chains: model, estimator, analyses, calibration"};
  app.require_subcommand(1, 1);
  Runner run;
  add_field_command(app, run);
  add_estimate_command(app, run);
  add_observability_command(app, run);
  add_sensitivity_command(app, run);
  add_experiment_command(app, run);
  add_tare_command(app, run);
  add_calibrate_command(app, run);
  add_settings_command(app, run);
  const int code = ballchain::app::parse_command_line(
      app, argc, argv, "ballchain_analyze",
      [&](const CLI::ParseError&) { return describe_unknown_subcommand(app, argc, argv); });
  if (code != ballchain::app::kContinue) return code;
  return run();
}

}  // namespace

// Any exception that escapes is one line and exit 2 (app_support.hpp).
int main(int argc, char** argv) {
  return ballchain::app::run_guarded("ballchain_analyze", [&] { return run(argc, argv); });
}
