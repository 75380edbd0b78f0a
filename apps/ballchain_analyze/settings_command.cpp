// SPDX-License-Identifier: BSD-3-Clause
// `settings`: for each MLX90393 (OSR, DIG_FILT) the datasheet allows at
// HALLCONF 0xC, at the setup's gain, the frame rate and the tip error a
// short simulated run of a motion gives per frame and with ShapeFilter;
// recommends the lowest filtered mean (docs/analyses.md).

#include <iostream>
#include <sstream>

#include "ballchain/analysis.hpp"
#include "ballchain/setup.hpp"
#include "commands.hpp"
#include "output.hpp"

namespace ballchain::analyze {

void add_settings_command(CLI::App& app, Runner& run) {
  struct Options {
    CommonOptions common;
    SettingsOptions settings;
    std::string motion = "hand";
  };
  auto o = std::make_shared<Options>();
  CLI::App* sub = app.add_subcommand(
      "settings",
      "Predict frame rate and filtered tip error for every allowed MLX90393 OSR / DIG_FILT at the setup's gain "
      "(simulated runs of a motion, datasheet noise) and recommend the lowest filtered mean tip error");
  add_common_options(*sub, o->common);
  sub->add_option("--motion", o->motion, "hold: a held shape; sweep: psi back and forth; hand: moves and holds")
      ->check(CLI::IsMember({"hold", "sweep", "hand"}))
      ->capture_default_str();
  sub->add_option("--speed-rad-s", o->settings.speed_rad_s, "Peak rate of (phi, psi) for sweep and hand, rad/s")
      ->check(finite_positive(100.0))
      ->capture_default_str();
  sub->add_option("--runs", o->settings.runs, "Simulated runs per setting (the same motions for every setting)")
      ->check(CLI::Range(1, 100))
      ->capture_default_str();
  sub->add_option("--duration-s", o->settings.duration_s, "Length of each run, s (statistics from 0.5 s on)")
      ->check(finite_range(1.0, 60.0))
      ->capture_default_str();
  sub->add_option("--seed", o->settings.seed, "Random seed")->capture_default_str();
  set_work(*sub, run, o->common, [o](const Setup& setup, RecordWriter& out) {
    SettingsOptions s = o->settings;
    s.motion = parse_motion(o->motion);
    const SettingsResult result = predict_settings(setup, s);
    const double L = result.chain_length_m;
    for (std::size_t i = 0; i < result.settings.size(); ++i) {
      const SettingPrediction& p = result.settings[i];
      nlohmann::ordered_json r;
      if (!o->common.csv) r["record"] = "setting";
      r["osr"] = p.osr;
      r["dig_filt"] = p.dig_filt;
      r["measurement_time_us"] = p.measurement_time_us;
      r["frame_rate_hz"] = p.frame_rate_hz;
      r["sigma_xy_uT"] = p.sigma_xy_T * 1e6;
      r["sigma_z_uT"] = p.sigma_z_T * 1e6;
      r["frames_per_run"] = p.frames;
      r["per_frame_mean_tip_error_mm"] = p.per_frame_mean_tip_error_m * 1e3;
      r["filtered_mean_tip_error_mm"] = p.filtered_mean_tip_error_m * 1e3;
      r["filtered_mean_tip_error_se_mm"] = p.filtered_mean_tip_error_se_m * 1e3;
      r["filtered_max_tip_error_mm"] = p.filtered_max_tip_error_m * 1e3;
      r["filtered_mean_tip_error_pct"] = 100.0 * p.filtered_mean_tip_error_m / L;
      r["current"] = p.current;
      r["recommended"] = static_cast<int>(i) == result.recommended;
      out.write(r);
    }
    if (!o->common.csv) {
      const SettingPrediction& best = result.settings[result.recommended];
      nlohmann::ordered_json r;
      r["record"] = "recommendation";
      r["motion"] = o->motion;
      r["speed_rad_s"] = s.speed_rad_s;
      r["osr"] = best.osr;
      r["dig_filt"] = best.dig_filt;
      r["frame_rate_hz"] = best.frame_rate_hz;
      r["filtered_mean_tip_error_mm"] = best.filtered_mean_tip_error_m * 1e3;
      if (result.current >= 0) {
        const SettingPrediction& now = result.settings[result.current];
        r["current_osr"] = now.osr;
        r["current_dig_filt"] = now.dig_filt;
        r["current_filtered_mean_tip_error_mm"] = now.filtered_mean_tip_error_m * 1e3;
      }
      std::ostringstream yaml;
      yaml << "settings: {osr: " << best.osr << ", dig_filt: " << best.dig_filt << "}";
      r["setup_yaml"] = yaml.str();
      out.write(r);
    }
    return 0;
  });
}

}  // namespace ballchain::analyze
