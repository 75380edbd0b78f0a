// ballchain_analyze: the model, the estimator, the paper's analyses and
// calibration from the command line. Contract: docs/design.md section 7.

#include <CLI/CLI.hpp>
#include <exception>
#include <iostream>
#include <string>

#include "ballchain/field_csv.hpp"
#include "ballchain/setup.hpp"
#include "commands.hpp"

namespace ballchain::analyze {

void add_common_options(CLI::App& sub, CommonOptions& common) {
  sub.add_option("--setup", common.setup_path, "Setup file (YAML), e.g. calib/paper_config_I.yaml")->required();
  sub.add_flag("--csv", common.csv, "CSV instead of JSON lines");
}

}  // namespace ballchain::analyze

int main(int argc, char** argv) {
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
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    // CLI11 reports an unknown first word as a missing subcommand; name it.
    std::string known;
    bool first_word_known = false;
    for (const CLI::App* sub : app.get_subcommands({})) {
      known += (known.empty() ? "" : ", ") + sub->get_name();
      first_word_known |= argc > 1 && sub->get_name() == argv[1];
    }
    if (argc > 1 && argv[1][0] != '-' && !first_word_known) {
      std::cerr << "ballchain_analyze: unknown subcommand '" << argv[1] << "' (one of: " << known << ")\n";
    } else {
      std::cerr << "ballchain_analyze: " << e.what() << " (see --help)\n";
    }
    return 2;
  }
  try {
    return run();
  } catch (const ballchain::SetupError& e) {
    std::cerr << "ballchain_analyze: " << e.what() << "\n";
    return 2;
  } catch (const ballchain::FieldCsvError& e) {
    std::cerr << "ballchain_analyze: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "ballchain_analyze: " << e.what() << "\n";
    return 1;
  }
}
