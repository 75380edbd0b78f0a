// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// AnyShapeEstimator and AnyShapeFilter: the estimator or filter a rig asks
// for, without a template parameter, for the edges (the server, Python,
// the CLI). A closed set: a variant over the instantiations the library
// ships, chosen from the rig's shape model (rig.shape_model.type) and its
// channel count (12, the paper's four sensors, at a fixed size; any other
// dynamic). The hot path stays fixed-size: each call is one std::visit and
// a copy of the sample into the instantiation's own buffer (no allocation).
// A model of your own is used through ShapeEstimator<M, N> directly.

#include <Eigen/Core>
#include <stdexcept>
#include <string>
#include <utility>
#include <variant>
#include <vector>

#include "ballchain/models/constant_curvature.hpp"
#include "ballchain/rig_model.hpp"
#include "ballchain/shape_estimator.hpp"
#include "ballchain/shape_filter.hpp"

namespace ballchain {

/// Ids of the shape models AnyShapeEstimator and AnyShapeFilter build
/// (a setup's shape_model.type).
inline std::vector<std::string> shipped_shape_models() { return {ConstantCurvature::info().id}; }

namespace detail {

/// An estimator or filter with its sample buffer, sized once.
template <typename Impl>
struct WithSample {
  template <typename... Args>
  explicit WithSample(const RigModel& rig, const Args&... args) : impl(rig, args...), q(rig.num_channels()) {}
  Impl impl;
  typename Impl::Channels q;
  const typename Impl::Channels& sample(const Eigen::Ref<const Eigen::VectorXd>& q_T) {
    if (q_T.size() != q.size()) {
      throw std::invalid_argument("shape estimator: got " + std::to_string(q_T.size()) + " channels, the rig has " +
                                  std::to_string(q.size()));
    }
    q = q_T;
    return q;
  }
};

/// The instantiations shipped for `Template<M, N>`: one per model, 12 or dynamic channels.
template <template <typename, int> class Template>
using Shipped = std::variant<WithSample<Template<ConstantCurvature, 12>>,
                             WithSample<Template<ConstantCurvature, Eigen::Dynamic>>>;

}  // namespace detail

/// Empty when the library ships a model of this id; otherwise what is wrong,
/// "unknown model 'ID' (known: ...)" (the setup loader and the builders below).
inline std::string unknown_shape_model(const std::string& type) {
  std::string known;
  for (const std::string& id : shipped_shape_models()) {
    if (id == type) return {};
    known += (known.empty() ? "" : ", ") + id;
  }
  return "unknown model '" + type + "' (known: " + known + ")";
}

namespace detail {

/// Throws std::invalid_argument unless the library ships the rig's model.
inline void check_shipped_model(const RigModel& rig) {
  if (const std::string why = unknown_shape_model(rig.shape_model.type); !why.empty()) {
    throw std::invalid_argument("shape_model.type: " + why);
  }
}

template <template <typename, int> class Template, typename... Args>
Shipped<Template> make_shipped(const RigModel& rig, const Args&... args) {
  check_shipped_model(rig);
  if (rig.num_channels() == 12) return Shipped<Template>(std::in_place_index<0>, rig, args...);
  return Shipped<Template>(std::in_place_index<1>, rig, args...);
}

/// What AnyShapeEstimator and AnyShapeFilter share: the variant, and the
/// questions every instantiation answers.
template <template <typename, int> class Template>
class AnyShipped {
 public:
  int num_channels() const {
    return std::visit([](const auto& e) { return e.impl.num_channels(); }, impl_);
  }
  const ShapeModelInfo& model_info() const {
    return std::visit([](const auto& e) -> const ShapeModelInfo& { return decltype(e.impl)::ShapeModel::info(); },
                      impl_);
  }
  /// The typed instance: f(Template<M, N>&).
  template <typename F>
  decltype(auto) visit(F&& f) {
    return std::visit([&](auto& e) -> decltype(auto) { return f(e.impl); }, impl_);
  }

 protected:
  template <typename... Args>
  explicit AnyShipped(const RigModel& rig, const Args&... args) : impl_(make_shipped<Template>(rig, args...)) {}
  Shipped<Template> impl_;
};

}  // namespace detail

class AnyShapeEstimator : public detail::AnyShipped<ShapeEstimator> {
 public:
  /// Throws std::invalid_argument for an unknown shape model and whatever
  /// ShapeEstimator's constructor throws.
  explicit AnyShapeEstimator(const RigModel& rig) : AnyShipped(rig) {}

  /// As ShapeEstimator::track / estimate; q_T has num_channels() entries.
  [[nodiscard]] ShapeEstimate track(const Eigen::Ref<const Eigen::VectorXd>& q_T) {
    return std::visit([&](auto& e) { return e.impl.track(e.sample(q_T)); }, impl_);
  }
  [[nodiscard]] ShapeEstimate estimate(const Eigen::Ref<const Eigen::VectorXd>& q_T) {
    return std::visit([&](auto& e) { return e.impl.estimate(e.sample(q_T)); }, impl_);
  }
  int grid_size() const {
    return std::visit([](const auto& e) { return e.impl.grid_size(); }, impl_);
  }
};

class AnyShapeFilter : public detail::AnyShipped<ShapeFilter> {
 public:
  explicit AnyShapeFilter(const RigModel& rig, const FilterOptions& options = FilterOptions())
      : AnyShipped(rig, options) {}

  /// As ShapeFilter::update.
  [[nodiscard]] FilterEstimate update(const Eigen::Ref<const Eigen::VectorXd>& q_T, double t_s,
                                      std::uint64_t exclude_mask = 0) {
    return std::visit([&](auto& f) { return f.impl.update(f.sample(q_T), t_s, exclude_mask); }, impl_);
  }
  void reset() {
    std::visit([](auto& f) { f.impl.reset(); }, impl_);
  }
};

/// Filters and smooths a recording with the rig's shape model (dynamic
/// channels; offline, allocates). As filter_and_smooth<M>.
inline std::vector<FilterEstimate> filter_and_smooth_any(const RigModel& rig, const std::vector<Eigen::VectorXd>& q_T,
                                                         const std::vector<double>& t_s,
                                                         const FilterOptions& options = FilterOptions(),
                                                         std::vector<FilterEstimate>* filtered = nullptr) {
  detail::check_shipped_model(rig);
  return filter_and_smooth<ConstantCurvature, Eigen::Dynamic>(rig, q_T, t_s, options, filtered);
}

}  // namespace ballchain
