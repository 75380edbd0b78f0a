// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Subcommands of ballchain_analyze. Each add_*_command registers its options
// on `app` and, when chosen, sets `run` to the work it does; run returns the
// process exit code (docs/design.md section 7: 2 bad usage or input, 1 runtime).

#include <CLI/CLI.hpp>
#include <functional>
#include <sstream>
#include <stdexcept>
#include <string>

#include "ballchain/field_csv.hpp"
#include "ballchain/setup.hpp"
#include "output.hpp"

namespace ballchain::analyze {

using Runner = std::function<int()>;

/// Options every subcommand has.
struct CommonOptions {
  std::string setup_path;
  bool csv = false;
};

/// A number in [lo, hi] (open at lo when lo_open). CLI11's Range,
/// PositiveNumber and NonNegativeNumber pass NaN (every comparison with it is
/// false); these test "inside", so NaN and inf fail.
inline CLI::Validator finite_range(double lo, double hi, bool lo_open = false) {
  return CLI::Validator(
      [lo, hi, lo_open](std::string& text) -> std::string {
        double v = 0.0;
        if (!CLI::detail::lexical_cast(text, v)) return "not a number: " + text;
        const bool inside = (lo_open ? v > lo : v >= lo) && v <= hi;
        if (inside) return "";
        return "must be in " + std::string(lo_open ? "(" : "[") + CLI::detail::to_string(lo) + ", " +
               CLI::detail::to_string(hi) + "], got " + text;
      },
      "FINITE in " + std::string(lo_open ? "(" : "[") + CLI::detail::to_string(lo) + ", " + CLI::detail::to_string(hi) +
          "]");
}
/// A number in (0, hi].
inline CLI::Validator finite_positive(double hi) { return finite_range(0.0, hi, true); }

/// Adds --setup and --csv to a subcommand.
void add_common_options(CLI::App& sub, CommonOptions& common);

/// Bad input (exit 2), printed as "ballchain_analyze: what".
class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
  /// "PATH: what", for a problem in the file at PATH.
  InputError(const std::string& path, const std::string& what) : std::runtime_error(path + ": " + what) {}
};

/// A labelled row's phi_deg in [-360, 360] and psi_deg in [0, 180] (NaN and
/// 1e308 fail); else InputError "PATH: line N: ...".
inline void check_labels(const FieldSample& sample, const std::string& path) {
  if (!sample.labelled()) return;
  const double phi = *sample.phi_deg, psi = sample.psi_deg ? *sample.psi_deg : 0.0;
  auto fail = [&](const char* key, double value, const char* range) {
    std::ostringstream what;  // 1e308 as 1e+308, not 309 digits
    what << "line " << sample.line << ": " << key << " " << value << " outside " << range;
    throw InputError(path, what.str());
  };
  if (!(phi >= -360.0 && phi <= 360.0)) fail("phi_deg", phi, "[-360, 360]");
  if (!(psi >= 0.0 && psi <= 180.0)) fail("psi_deg", psi, "[0, 180]");
}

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
