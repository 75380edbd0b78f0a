// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// A path of (phi, psi), rad: minimum-jerk moves and holds, back to back: the
// trajectories of the experiment's stream and of the settings predictor's
// motions (private to ballchain::analysis).

#include <Eigen/Core>
#include <algorithm>
#include <vector>

namespace ballchain::detail {

inline double min_jerk(double s) { return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s); }

// A path of (phi, psi), rad: minimum-jerk moves and holds, back to back.
class Path {
 public:
  struct Segment {
    double t0 = 0.0, t1 = 0.0;
    Eigen::Vector2d from = Eigen::Vector2d::Zero(), to = Eigen::Vector2d::Zero();
    int fixture = -1;  // a hold at this fixture; -1: a move (or an unnamed hold)
  };

  explicit Path(const Eigen::Vector2d& start) : end_(start) {}
  void hold(double duration_s, int fixture = -1) { add(end_, duration_s, fixture); }
  void move(const Eigen::Vector2d& to, double duration_s) { add(to, duration_s, -1); }
  double duration() const { return segments_.empty() ? 0.0 : segments_.back().t1; }
  const Eigen::Vector2d& end() const { return end_; }
  const std::vector<Segment>& segments() const { return segments_; }

  /// (phi, psi) at time t (clamped to the path), and the segment index.
  Eigen::Vector2d at(double t, int* segment = nullptr) const {
    auto it = std::lower_bound(segments_.begin(), segments_.end(), t,
                               [](const Segment& s, double time) { return s.t1 < time; });
    if (it == segments_.end()) --it;
    if (segment != nullptr) *segment = static_cast<int>(it - segments_.begin());
    const double span = it->t1 - it->t0;
    const double u = span > 0.0 ? std::clamp((t - it->t0) / span, 0.0, 1.0) : 1.0;
    return it->from + min_jerk(u) * (it->to - it->from);
  }

 private:
  void add(const Eigen::Vector2d& to, double duration_s, int fixture) {
    Segment s;
    s.t0 = duration();
    s.t1 = s.t0 + duration_s;
    s.from = end_;
    s.to = to;
    s.fixture = fixture;
    segments_.push_back(s);
    end_ = to;
  }

  Eigen::Vector2d end_;
  std::vector<Segment> segments_;
};

}  // namespace ballchain::detail
