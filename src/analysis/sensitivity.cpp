// SPDX-License-Identifier: BSD-3-Clause
// The sensitivity Monte Carlo (the paper's Table II; ballchain/analysis.hpp).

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
#include "analysed_model.hpp"

namespace ballchain {

namespace {

std::string number_text(double value) {
  std::ostringstream text;  // -5, 1001, nan, inf: as a user would type them
  text << value;
  return text.str();
}

// "name: must be <rule>, got <the first value that breaks it>"; empty when none does.
template <typename Keeps>
std::string first_breach(const char* name, const std::vector<double>& values, Keeps keeps, const std::string& rule) {
  for (double value : values) {
    if (!keeps(value)) return std::string(name) + ": must be " + rule + ", got " + number_text(value);
  }
  return {};
}

}  // namespace


std::string sensitivity_options_error(const SensitivityOptions& options) {
  const auto noise_level = [](double pct) { return pct >= 0.0 && pct <= kMaxSensitivityNoisePct; };  // NaN fails
  const auto finite = [](double value) { return std::isfinite(value); };
  const std::string noise_range = "in [0, " + number_text(kMaxSensitivityNoisePct) + "]";
  if (std::string e = first_breach("noise_pct", options.noise_pct, noise_level, noise_range); !e.empty()) return e;
  if (options.samples < 1) return "samples: must be >= 1, got " + std::to_string(options.samples);
  if (std::string e = first_breach("phi_deg", options.phi_deg, finite, "finite"); !e.empty()) return e;
  return first_breach("psi_deg", options.psi_deg, finite, "finite");
}

bool SensitivityOptions::IsValid(std::string* error) const {
  const std::string why = sensitivity_options_error(*this);
  if (error != nullptr) *error = why;
  return why.empty();
}

std::vector<SensitivityRow> sensitivity_analysis(const Setup& setup, const SensitivityOptions& options) {
  if (const std::string error = sensitivity_options_error(options); !error.empty()) throw std::invalid_argument(error);
  // The Monte Carlo's noise is the same on x, y and z (a fraction of |q|, or
  // of each |q_i| regardless of axis): the estimator is told so (equal
  // noise_T on every axis, hence uniform channel weights, as the paper's
  // estimator without region gains), not the datasheet's z / xy ratio.
  detail::check_analysed_model(setup, "sensitivity");
  Setup uniform = setup;
  for (SensorSpec& s : uniform.sensors) s.noise_T = Eigen::Vector3d::Constant(1e-6);
  ShapeEstimator<detail::AnalysedModel> estimator(rig_model(uniform));
  const FieldModel<detail::AnalysedModel>& model = estimator.model();
  const double length_m = model.chain_length_m();
  std::vector<SensitivityRow> rows;
  const int total = static_cast<int>(options.phi_deg.size() * options.psi_deg.size());
  int config = 0;
  for (double phi : options.phi_deg) {
    for (double psi : options.psi_deg) {
      const detail::AnalysedModel::Params x = detail::slice_params(model.shape_model(), phi, psi);
      const Eigen::VectorXd q = model.field_T(x);
      const Eigen::Vector3d tip = model.tip_m(x);
      for (std::size_t l = 0; l < options.noise_pct.size(); ++l) {
        std::seed_seq seq{static_cast<std::uint64_t>(options.seed), static_cast<std::uint64_t>(config),
                          static_cast<std::uint64_t>(l)};
        std::mt19937_64 rng(seq);
        std::normal_distribution<double> normal(0.0, 1.0);
        const double fraction = options.noise_pct[l] / 300.0;
        double max_e = 0.0, sum_e = 0.0;
        for (int s = 0; s < options.samples; ++s) {
          Eigen::VectorXd noisy = q;
          for (int i = 0; i < q.size(); ++i) {
            const double sigma = fraction * (options.reference == NoiseReference::kChannel ? std::abs(q[i]) : q.norm());
            noisy[i] += sigma * normal(rng);
          }
          const ShapeEstimate e = estimator.estimate(noisy);
          const double err = (e.tip_m - tip).norm();
          max_e = std::max(max_e, err);
          sum_e += err;
        }
        SensitivityRow row;
        row.phi_deg = phi;
        row.psi_deg = psi;
        row.noise_pct = options.noise_pct[l];
        row.max_tip_error_pct = 100.0 * max_e / length_m;
        row.mean_tip_error_pct = 100.0 * sum_e / options.samples / length_m;
        rows.push_back(row);
      }
      ++config;
      if (options.progress) options.progress(config, total);
    }
  }
  return rows;
}

}  // namespace ballchain
