// SPDX-License-Identifier: BSD-3-Clause
// Estimate, ShapeEstimator, FilterOptions, FilterEstimate, ShapeFilter and
// the offline filter_and_smooth, over AnyShapeEstimator / AnyShapeFilter: the
// setup's shape model, fixed-size for four sensors (the server's), else
// dynamic; all compiled once in ballchain::model.
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <variant>

#include "arrays.hpp"
#include "ballchain/any_estimator.hpp"
#include "ballchain/setup.hpp"
#include "bindings.hpp"

namespace ballchain::python {

using namespace nb::literals;

namespace {

/// An Estimate from ShapeFilter: the filter's posterior as an Estimate, and
/// the filter's own outputs (FilterEstimate) beside it.
struct FilterResult : ShapeEstimate {
  explicit FilterResult(const FilterEstimate& f) : ShapeEstimate(f.shape), filter(f) {}
  FilterEstimate filter;
};

RowMatrix balls_rows(const ShapeEstimate& e) { return RowMatrix(e.ball_m.transpose()); }

std::vector<int> dropped_channels(const ShapeEstimate& e) {
  std::vector<int> out;
  const std::uint64_t mask = e.dropped_not_finite | e.dropped_saturated;
  for (int i = 0; i < 64; ++i) {
    if (mask >> i & 1u) out.push_back(i);
  }
  return out;
}

// CC's gamma, phi and psi of an estimate (NaN for another model).
Eigen::Vector2d cc_gamma(const ShapeEstimate& e) {
  return is_constant_curvature(e.model) ? Eigen::Vector2d(e.params)
                                        : Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN());
}
double cc_phi(const ShapeEstimate& e) { return is_constant_curvature(e.model) ? phi_from_gamma(e.params) : std::nan(""); }
double cc_psi(const ShapeEstimate& e) { return is_constant_curvature(e.model) ? psi_from_gamma(e.params) : std::nan(""); }

std::vector<std::string> param_names(const ShapeEstimate& e) {
  std::vector<std::string> names;
  for (Eigen::Index i = 0; e.model != nullptr && i < e.params.size(); ++i) names.emplace_back(e.model->param_names[i]);
  return names;
}

std::string estimate_repr(const ShapeEstimate& e, const char* type) {
  char buffer[200];
  std::snprintf(buffer, sizeof buffer, "%s(status='%s', phi=%.2f deg, psi=%.2f deg, tip_m=[%.5f, %.5f, %.5f], chi=%.3g)",
                type, to_string(e.status), cc_phi(e) * kDegPerRad, cc_psi(e) * kDegPerRad, e.tip_m.x(), e.tip_m.y(),
                e.tip_m.z(), e.chi);
  return buffer;
}

void bind_estimate(nb::module_& m) {
  nb::class_<ShapeEstimate>(m, "Estimate", "One shape estimate (ShapeEstimator.estimate / track).")
      .def_prop_ro("model", [](const ShapeEstimate& e) { return std::string(e.model != nullptr ? e.model->id : ""); },
                   "The shape model's id, e.g. 'constant_curvature'.")
      .def_prop_ro("params", [](const ShapeEstimate& e) { return Eigen::VectorXd(e.params); },
                   "The model's parameters, in its units (dim,); constant curvature: gamma.")
      .def_prop_ro("param_names", &param_names, "Names of params, e.g. ['gamma_x', 'gamma_y'].")
      .def_prop_ro("params_std", [](const ShapeEstimate& e) { return Eigen::VectorXd(e.params_std()); },
                   "Standard deviation of each parameter (infinite when unknown).")
      .def_prop_ro("params_cov", [](const ShapeEstimate& e) { return Eigen::MatrixXd(e.params_cov); },
                   "Covariance of params (dim, dim).")
      .def_prop_ro("gamma", &cc_gamma, "Constant curvature's shape parameter, rad (2,) (NaN for another model).")
      .def_prop_ro("phi", &cc_phi, "Bending plane, rad (constant curvature).")
      .def_prop_ro("psi", &cc_psi, "Total bending angle, rad (constant curvature).")
      .def_prop_ro("tip_m", [](const ShapeEstimate& e) { return e.tip_m; }, "Tip, world frame, m (3,).")
      .def_prop_ro("tip_cov_m2", [](const ShapeEstimate& e) { return e.tip_cov_m2; },
                   "Tip covariance, m^2 (3, 3); infinite diagonal when unobservable.")
      .def_prop_ro("gamma_cov", [](const ShapeEstimate& e) { return Eigen::MatrixXd(e.params_cov); },
                   "Covariance of gamma, rad^2 (constant curvature: params_cov).")
      .def_prop_ro("balls_m", &balls_rows, "Ball centres, world frame, m (num_balls, 3).")
      .def_ro("chi", &ShapeEstimate::chi, "Observability: reciprocal condition number of the weighted Jacobian.")
      .def_prop_ro("status", [](const ShapeEstimate& e) { return std::string(to_string(e.status)); },
                   "'converged', 'iteration_limit', 'invalid_input', 'solver_failure', 'model_mismatch', "
                   "'no_signal' or 'unobservable'.")
      .def_prop_ro("usable", &ShapeEstimate::usable, "The solve converged: the estimate may be used.")
      .def_ro("ambiguous", &ShapeEstimate::ambiguous, "A distinct second minimum has near-equal cost.")
      .def_prop_ro("runner_up_gamma", [](const ShapeEstimate& e) { return Eigen::VectorXd(e.runner_up_params); })
      .def_ro("iterations", &ShapeEstimate::iterations)
      .def_ro("cost", &ShapeEstimate::cost, "0.5 |K (q(gamma) - q)|^2, residual units (uT^2 by default).")
      .def_ro("residual_rms_T", &ShapeEstimate::residual_rms_T)
      .def_ro("residual_chi2", &ShapeEstimate::residual_chi2)
      .def_ro("residual_chi2_bound", &ShapeEstimate::residual_chi2_bound)
      .def_ro("noise_T", &ShapeEstimate::noise_T)
      .def_ro("channels_used", &ShapeEstimate::channels_used)
      .def_prop_ro("dropped_channels", &dropped_channels, "Channels left out: not finite or saturated.")
      .def_ro("covariance_known", &ShapeEstimate::covariance_known)
      .def_ro("cold_start", &ShapeEstimate::cold_start)
      .def_ro("lost_track_recovered", &ShapeEstimate::lost_track_recovered)
      .def("__repr__", [](const ShapeEstimate& e) { return estimate_repr(e, "Estimate"); });
}

// ---------------------------------------------------------------------------
// ShapeEstimator: the fixed-size estimator for four sensors, else the dynamic one.

class PyShapeEstimator {
 public:
  explicit PyShapeEstimator(const Setup& setup) : impl_(rig_model(setup)) { q_.resize(impl_.num_channels()); }
  ShapeEstimate estimate(ArrayLike q) { return impl_.estimate(read(q)); }
  ShapeEstimate track(ArrayLike q) { return impl_.track(read(q)); }
  int num_channels() const { return impl_.num_channels(); }
  int grid_size() const { return impl_.grid_size(); }

 private:
  // NaN is a dropped channel (the estimator's convention), so it passes.
  const Eigen::VectorXd& read(ArrayLike q) {
    read_vector(q, "q", Finite::kAllowNaN, q_);
    return q_;
  }
  AnyShapeEstimator impl_;
  Eigen::VectorXd q_;  // the sample, sized once
};

void bind_estimator(nb::module_& m) {
  nb::class_<PyShapeEstimator>(m, "ShapeEstimator",
                               "Per-frame shape estimation (Levenberg-Marquardt on the field model): a cold start "
                               "from the grid (estimate) or warm-started along a stream (track).")
      .def(nb::init<const Setup&>(), "setup"_a)
      .def("estimate", &PyShapeEstimator::estimate, "q"_a,
           "Cold start with no prior (and resets the track). q: raw readings, tesla, (3 m,) in the sensors' "
           "frames (the setup's offsets are subtracted here); NaN drops a channel.")
      .def("track", &PyShapeEstimator::track, "q"_a, "Warm-started from the last estimate (a cold start when lost).")
      .def_prop_ro("num_channels", &PyShapeEstimator::num_channels)
      .def_prop_ro("grid_size", &PyShapeEstimator::grid_size, "Grid points scored by a cold start.");
}

// ---------------------------------------------------------------------------
// ShapeFilter

void bind_filter_options(nb::module_& m) {
  nb::class_<FilterOptions>(m, "FilterOptions",
                            "ShapeFilter's options (defaults as in C++, ballchain/shape_filter.hpp). An empty "
                            "sigma_T means the setup's noise.")
      .def(nb::init<>())
      .def_rw("sigma_T", &FilterOptions::sigma_T)
      .def_rw("model_sigma_T", &FilterOptions::model_sigma_T)
      .def_rw("adapt_noise_scale", &FilterOptions::adapt_noise_scale)
      .def_rw("noise_scale_window_s", &FilterOptions::noise_scale_window_s)
      .def_rw("min_noise_scale", &FilterOptions::min_noise_scale)
      .def_rw("max_noise_scale", &FilterOptions::max_noise_scale)
      .def_rw("adaptive", &FilterOptions::adaptive)
      .def_rw("accel_psd", &FilterOptions::accel_psd)
      .def_rw("hold_psd", &FilterOptions::hold_psd)
      .def_rw("hold_rate_sigma_rad_s", &FilterOptions::hold_rate_sigma_rad_s)
      .def_rw("slow_walk_psd", &FilterOptions::slow_walk_psd)
      .def_rw("slow_accel_psd", &FilterOptions::slow_accel_psd)
      .def_rw("fast_accel_psd", &FilterOptions::fast_accel_psd)
      .def_rw("mean_hold_s", &FilterOptions::mean_hold_s)
      .def_rw("mean_slow_s", &FilterOptions::mean_slow_s)
      .def_rw("mean_fast_s", &FilterOptions::mean_fast_s)
      .def_rw("initial_rate_sigma_rad_s", &FilterOptions::initial_rate_sigma_rad_s)
      .def_rw("max_iterations", &FilterOptions::max_iterations)
      .def_rw("step_tolerance_rad", &FilterOptions::step_tolerance_rad)
      .def_rw("gate_innovations", &FilterOptions::gate_innovations)
      .def_rw("gate_tail_probability", &FilterOptions::gate_tail_probability)
      .def_rw("divergence_rejections", &FilterOptions::divergence_rejections)
      .def_rw("divergence_nis_ratio", &FilterOptions::divergence_nis_ratio)
      .def_rw("nis_window_s", &FilterOptions::nis_window_s)
      .def_rw("max_gap_s", &FilterOptions::max_gap_s)
      .def_rw("min_step_s", &FilterOptions::min_step_s);
}

void bind_filter_estimate(nb::module_& m) {
  nb::class_<FilterResult, ShapeEstimate>(m, "FilterEstimate",
                                          "An Estimate from ShapeFilter.update: the filter's posterior, and the "
                                          "filter's state.")
      .def_prop_ro("params_rate", [](const FilterResult& r) { return Eigen::VectorXd(r.filter.params_rate); },
                   "d params / dt, the model's units per second (dim,).")
      .def_prop_ro("gamma_rate", [](const FilterResult& r) { return Eigen::VectorXd(r.filter.params_rate); },
                   "d gamma / dt, rad/s (2,) (constant curvature: params_rate).")
      .def_prop_ro("gamma_rate_cov", [](const FilterResult& r) { return Eigen::MatrixXd(r.filter.params_rate_cov()); })
      .def_prop_ro("state_cov", [](const FilterResult& r) { return Eigen::MatrixXd(r.filter.state_cov); },
                   "Covariance of (params, params_rate) (2 dim, 2 dim).")
      .def_prop_ro("filter_status", [](const FilterResult& r) { return std::string(to_string(r.filter.status)); },
                   "'updated', 'gated', 'predicted', 'initialised', 'reinitialised', 'not_initialised' or "
                   "'time_fault' (the clock did not advance: the frame's own estimate).")
      .def_prop_ro("reinit_cause", [](const FilterResult& r) { return std::string(to_string(r.filter.reinit_cause)); })
      .def_prop_ro("gated", [](const FilterResult& r) { return r.filter.gated; })
      .def_prop_ro("reinitialised", [](const FilterResult& r) { return r.filter.reinitialised; })
      .def_prop_ro("nis", [](const FilterResult& r) { return r.filter.nis; }, "Normalised innovation squared.")
      .def_prop_ro("nis_dof", [](const FilterResult& r) { return r.filter.nis_dof; })
      .def_prop_ro("noise_scale", [](const FilterResult& r) { return r.filter.noise_scale; })
      .def_prop_ro("mode_probability", [](const FilterResult& r) { return r.filter.mode_probability; },
                   "IMM probabilities of the hold, slow and fast models (3,).")
      .def_prop_ro("t_s", [](const FilterResult& r) { return r.filter.t_s; })
      .def_prop_ro("dt_s", [](const FilterResult& r) { return r.filter.dt_s; })
      .def("__repr__", [](const FilterResult& r) { return estimate_repr(r, "FilterEstimate"); });
}

class PyShapeFilter {
 public:
  PyShapeFilter(const Setup& setup, const FilterOptions& options) : impl_(rig_model(setup), options) {
    q_.resize(impl_.num_channels());
  }
  FilterResult update(ArrayLike q, double t_s, std::uint64_t exclude) {
    if (!std::isfinite(t_s)) raise_value_error("t_s", "not finite");
    read_vector(q, "q", Finite::kAllowNaN, q_);
    return FilterResult(impl_.update(q_, t_s, exclude));
  }
  void reset() { impl_.reset(); }
  int num_channels() const { return impl_.num_channels(); }

 private:
  AnyShapeFilter impl_;
  Eigen::VectorXd q_;  // the sample, sized once
};

// One frame per row: gamma (n, 2), phi_rad, psi_rad, chi (n,), tip_m (n, 3),
// tip_cov_m2 (n, 3, 3), gamma_rate (n, 2), usable (n,), status (list).
nb::dict run_dict(const std::vector<FilterEstimate>& run) {
  const size_t n = run.size();
  std::vector<double> gamma(2 * n), rate(2 * n), phi(n), psi(n), chi(n), tip(3 * n), cov(9 * n);
  nb::list status;
  std::vector<double> initialised(n);
  for (size_t i = 0; i < n; ++i) {
    const ShapeEstimate& e = run[i].shape;
    const Eigen::Vector2d g = cc_gamma(e);
    for (int k = 0; k < 2; ++k) gamma[2 * i + k] = g[k], rate[2 * i + k] = run[i].params_rate.size() == 2 ? run[i].params_rate[k] : 0.0;
    for (int k = 0; k < 3; ++k) tip[3 * i + k] = e.tip_m[k];
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) cov[9 * i + 3 * r + c] = e.tip_cov_m2(r, c);
    }
    phi[i] = cc_phi(e), psi[i] = cc_psi(e), chi[i] = e.chi;
    initialised[i] = run[i].status != FilterStatus::kNotInitialised;
    status.append(to_string(run[i].status));
  }
  nb::dict d;
  d["gamma"] = numpy_array(std::move(gamma), {n, 2});
  d["gamma_rate"] = numpy_array(std::move(rate), {n, 2});
  d["phi_rad"] = numpy_array(std::move(phi), {n});
  d["psi_rad"] = numpy_array(std::move(psi), {n});
  d["chi"] = numpy_array(std::move(chi), {n});
  d["tip_m"] = numpy_array(std::move(tip), {n, 3});
  d["tip_cov_m2"] = numpy_array(std::move(cov), {n, 3, 3});
  d["initialised"] = nb::module_::import_("numpy").attr("asarray")(numpy_array(std::move(initialised), {n}), "dtype"_a = "bool");
  d["filter_status"] = status;
  return d;
}

// options by value: the run reads them without the GIL, while Python may change the object.
nb::dict filter_and_smooth_arrays(const Setup& setup, ArrayLike q_obj, ArrayLike t_obj, FilterOptions options) {
  const RigModel rig = rig_model(setup);
  const RowMatrix q = matrix_arg(q_obj, "q", -1, rig.num_channels(), Finite::kAllowNaN);
  const Eigen::VectorXd t = vector_arg(t_obj, "t_s", q.rows(), Finite::kRequired);
  std::vector<FilterEstimate> filtered, smoothed;
  {
    nb::gil_scoped_release release;
    std::vector<Eigen::VectorXd> frames(q.rows());
    for (Eigen::Index i = 0; i < q.rows(); ++i) frames[i] = q.row(i).transpose();
    smoothed = filter_and_smooth_any(rig, frames, std::vector<double>(t.data(), t.data() + t.size()), options,
                                     &filtered);
  }
  nb::dict d;
  d["filtered"] = run_dict(filtered);
  d["smoothed"] = run_dict(smoothed);
  return d;
}

void bind_filter(nb::module_& m) {
  nb::class_<PyShapeFilter>(m, "ShapeFilter",
                            "Estimation over time: an IMM of hold, slow and fast constant-velocity models, iterated "
                            "EKF on the field model, innovation gating and re-initialisation from the cold start.")
      .def(nb::init<const Setup&, const FilterOptions&>(), "setup"_a, "options"_a = FilterOptions())
      .def("update", &PyShapeFilter::update, "q"_a, "t_s"_a, "exclude_mask"_a = 0,
           "One frame (raw readings, tesla, (3 m,); NaN drops a channel) at time t_s (seconds, increasing). "
           "Bit i of exclude_mask leaves channel i out. Returns a FilterEstimate.")
      .def("reset", &PyShapeFilter::reset, "Forget the state: the next update cold-starts.")
      .def_prop_ro("num_channels", &PyShapeFilter::num_channels);
  m.def("filter_and_smooth", &filter_and_smooth_arrays, "setup"_a, "q"_a, "t_s"_a, "options"_a = FilterOptions(),
        "Filters a recording q (n, 3 m) at times t_s (n,) and smooths it (Rauch-Tung-Striebel), without the "
        "GIL: {'filtered': arrays, 'smoothed': arrays}, each with gamma, gamma_rate (n, 2), phi_rad, psi_rad, "
        "chi (n,), tip_m (n, 3), tip_cov_m2 (n, 3, 3), initialised (n,) and filter_status (list).");
}

}  // namespace

void bind_estimation(nb::module_& m) {
  bind_estimate(m);
  bind_estimator(m);
  bind_filter_options(m);
  bind_filter_estimate(m);
  bind_filter(m);
}

}  // namespace ballchain::python
