// SPDX-License-Identifier: BSD-3-Clause
// Choosing the MLX90393 setting: the predicted filtered tip error of each
// (OSR, DIG_FILT) for a motion (ballchain/analysis.hpp).

#include "ballchain/analysis.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <map>
#include <memory>
#include <sstream>
#include <stdexcept>

#include "ballchain/calibration.hpp"
#include "ballchain/constants.hpp"
#include "ballchain/chain_kinematics.hpp"
#include "ballchain/channel_noise.hpp"
#include "ballchain/sensor_noise.hpp"
#include "ballchain/shape_estimator.hpp"
#include "ballchain/shape_filter.hpp"
#include "ballchain/trajectory.hpp"
#include "analysed_model.hpp"

namespace ballchain {


const char* to_string(Motion motion) {
  switch (motion) {
    case Motion::kHold:
      return "hold";
    case Motion::kSweep:
      return "sweep";
    case Motion::kHand:
      return "hand";
  }
  return "?";
}

Motion parse_motion(const std::string& name) {
  for (Motion m : {Motion::kHold, Motion::kSweep, Motion::kHand}) {
    if (name == to_string(m)) return m;
  }
  throw std::invalid_argument("unknown motion '" + name + "' (hold, sweep or hand)");
}

namespace {

// (phi, psi) of one run of a motion, rad, over [0, duration_s].
std::function<Eigen::Vector2d(double)> make_motion(const SettingsOptions& o, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  const double phi0 = -kPi + 2.0 * kPi * uniform(rng);
  switch (o.motion) {
    case Motion::kHold: {
      const Eigen::Vector2d at(phi0, 0.3 + 2.2 * uniform(rng));
      return [at](double) { return at; };
    }
    case Motion::kSweep: {
      const double amplitude = 0.9, centre = 1.3, phase = 2.0 * kPi * uniform(rng);
      const double omega = o.speed_rad_s / amplitude;
      return [=](double t) { return Eigen::Vector2d(phi0, centre + amplitude * std::sin(omega * t + phase)); };
    }
    case Motion::kHand:
      break;
  }
  auto path = std::make_shared<ShapePath>(Eigen::Vector2d(phi0, 0.4 + 1.8 * uniform(rng)));
  path->hold(0.2 + 0.6 * uniform(rng));
  while (path->duration() < o.duration_s) {
    const Eigen::Vector2d step(-0.8 + 1.6 * uniform(rng), -0.8 + 1.6 * uniform(rng));
    Eigen::Vector2d to = path->end() + step;
    to[1] = std::clamp(to[1], 0.2, 2.6);
    // Minimum jerk peaks at 1.875 times its mean rate.
    path->move(to, std::max(0.05, 1.875 * (to - path->end()).norm() / o.speed_rad_s));
    path->hold(0.2 + 0.6 * uniform(rng));
  }
  return [path](double t) { return path->at(t); };
}

}  // namespace

SettingsResult predict_settings(const Setup& setup, const SettingsOptions& o) {
  if (std::string why; !o.IsValid(&why)) throw std::invalid_argument(why);
  detail::check_analysed_model(setup, "settings");
  const FieldModel<detail::AnalysedModel> model(rig_model(setup));
  Eigen::VectorXd offset(setup.num_channels());
  for (int j = 0; j < setup.num_sensors(); ++j) offset.segment<3>(3 * j) = setup.sensors[j].offset_T;

  // The runs' motions and the true tip on the evaluation grid: the same for
  // every setting.
  std::vector<std::function<Eigen::Vector2d(double)>> motions;
  std::vector<double> eval_t;
  for (double t = o.warmup_s; t <= o.duration_s + 1e-12; t += o.eval_period_s) eval_t.push_back(t);
  std::vector<std::vector<Eigen::Vector3d>> eval_tip(o.runs);
  for (int r = 0; r < o.runs; ++r) {
    std::seed_seq seq{static_cast<std::uint64_t>(o.seed), static_cast<std::uint64_t>(r), std::uint64_t{0x5e771}};
    std::mt19937_64 rng(seq);
    motions.push_back(make_motion(o, rng));
    for (double t : eval_t) {
      const Eigen::Vector2d pp = motions[r](t);
      eval_tip[r].push_back(model.tip_m(model.shape_model().from_slice(pp)));
    }
  }

  const SensorSettings own = setup.sensors.front().settings_in_force();
  SettingsResult result;
  result.chain_length_m = setup.chain.length_m();
  for (int osr = 0; osr <= 3; ++osr) {
    for (int dig_filt = 0; dig_filt <= 7; ++dig_filt) {
      if (!mlx90393_allowed_at_hallconf_0xC(osr, dig_filt)) continue;
      // The setup at this setting; a measured noise_T was measured at
      // another one: dropped, the datasheet's for this setting instead.
      Setup candidate = setup;
      for (SensorSpec& s : candidate.sensors) {
        SensorSettings c = s.settings_in_force();
        c.osr = osr;
        c.dig_filt = dig_filt;
        s.settings = c;
        s.noise_T.reset();
      }
      const Eigen::VectorXd sigma = datasheet_noise_T(candidate);
      const Eigen::VectorXd lsb = reading_lsb_T(candidate);
      SettingPrediction p;
      p.osr = osr;
      p.dig_filt = dig_filt;
      p.measurement_time_us = frame_period_us(candidate);
      p.frame_rate_hz = 1e6 / p.measurement_time_us;
      p.sigma_xy_T = sigma[0];
      p.sigma_z_T = sigma[2];
      p.current = osr == own.osr && dig_filt == own.dig_filt;
      const double T = 1e-6 * p.measurement_time_us;
      const int frames = static_cast<int>(std::floor(o.duration_s / T + 1e-9));
      p.frames = frames;
      FilterOptions filter_options;
      filter_options.sigma_T = sigma;
      TipErrorStats per_frame_all, filtered_all;
      std::vector<double> run_means;
      for (int r = 0; r < o.runs; ++r) {
        std::seed_seq seq{static_cast<std::uint64_t>(o.seed), static_cast<std::uint64_t>(r),
                          static_cast<std::uint64_t>(osr), static_cast<std::uint64_t>(dig_filt), std::uint64_t{1}};
        std::mt19937_64 rng(seq);
        std::normal_distribution<double> normal(0.0, 1.0);
        ShapeEstimator<detail::AnalysedModel> per_frame(rig_model(candidate));
        ShapeFilter<detail::AnalysedModel> filter(rig_model(candidate), filter_options);
        std::vector<Eigen::Vector3d> tip_track(frames), tip_filter(frames);
        for (int k = 0; k < frames; ++k) {
          const double t_mid = (k + 0.5) * T;
          const Eigen::Vector2d pp = motions[r](t_mid);
          Eigen::VectorXd q = model.field_T(model.shape_model().from_slice(pp)) + offset;
          for (int i = 0; i < q.size(); ++i) {
            q[i] += sigma[i] * normal(rng);
            q[i] = lsb[i] * std::round(q[i] / lsb[i]);
          }
          tip_track[k] = per_frame.track(q).tip_m;
          tip_filter[k] = filter.update(q, t_mid).shape.tip_m;
        }
        TipErrorStats per_frame_run, filtered_run;
        for (std::size_t i = 0; i < eval_t.size(); ++i) {
          // The last frame completed by now: (k + 1) T <= t.
          const int k = static_cast<int>(std::floor(eval_t[i] / T + 1e-9)) - 1;
          if (k < 0 || k >= frames) continue;
          per_frame_run.add((tip_track[k] - eval_tip[r][i]).norm());
          filtered_run.add((tip_filter[k] - eval_tip[r][i]).norm());
        }
        run_means.push_back(filtered_run.mean_m);
        per_frame_all.merge(per_frame_run);
        filtered_all.merge(filtered_run);
      }
      p.per_frame_mean_tip_error_m = per_frame_all.mean_m;
      p.filtered_mean_tip_error_m = filtered_all.mean_m;
      p.filtered_max_tip_error_m = filtered_all.max_m;
      if (o.runs > 1) {
        double ss = 0.0;
        for (double m : run_means) ss += (m - filtered_all.mean_m) * (m - filtered_all.mean_m);
        p.filtered_mean_tip_error_se_m = std::sqrt(ss / (o.runs - 1) / o.runs);
      }
      if (p.current) result.current = static_cast<int>(result.settings.size());
      result.settings.push_back(p);
    }
  }
  for (std::size_t i = 0; i < result.settings.size(); ++i) {
    if (result.recommended < 0 ||
        result.settings[i].filtered_mean_tip_error_m < result.settings[result.recommended].filtered_mean_tip_error_m) {
      result.recommended = static_cast<int>(i);
    }
  }
  return result;
}

}  // namespace ballchain
