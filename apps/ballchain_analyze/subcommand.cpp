// SPDX-License-Identifier: BSD-3-Clause
// The skeleton every subcommand shares (commands.hpp): common options, the
// setup, the record writer, and one place that turns errors into exit codes.

#include <exception>
#include <iostream>

#include "app_support.hpp"
#include "ballchain/field_csv.hpp"
#include "commands.hpp"

namespace ballchain::analyze {
namespace {

constexpr const char* kProgram = "ballchain_analyze";

int run_work(const CommonOptions& common, const Work& work) {
  try {
    std::optional<Setup> setup = app::load_setup(kProgram, common.setup_path);
    if (!setup) return app::kExitUsage;
    RecordWriter out(std::cout, common.csv);
    return work(*setup, out);
  } catch (const InputError& e) {
    std::cerr << kProgram << ": " << e.what() << "\n";
    return app::kExitUsage;
  } catch (const SetupError& e) {
    std::cerr << kProgram << ": " << e.what() << "\n";
    return app::kExitUsage;
  } catch (const FieldCsvError& e) {
    std::cerr << kProgram << ": " << e.what() << "\n";
    return app::kExitUsage;
  } catch (const std::exception& e) {
    std::cerr << kProgram << ": " << e.what() << "\n";
    return app::kExitRuntime;
  }
}

}  // namespace

void add_common_options(CLI::App& sub, CommonOptions& common) {
  sub.add_option("--setup", common.setup_path, "Setup file (YAML), e.g. calib/paper_config_I.yaml")->required();
  sub.add_flag("--csv", common.csv, "CSV instead of JSON lines");
}

void set_work(CLI::App& sub, Runner& run, const CommonOptions& common, Work work) {
  sub.callback([&run, &common, work = std::move(work)] {
    run = [&common, work] { return run_work(common, work); };
  });
}

}  // namespace ballchain::analyze
