// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The statistics the estimator and the filter share: the reciprocal
// condition number of a Jacobian from its Gram matrix, and the chi-square
// tail (regularised upper incomplete gamma) and its quantile.

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>

namespace ballchain {

namespace detail {

/// sigma_min / sigma_max of a matrix with two columns, from its 2x2 Gram matrix.
inline double reciprocal_condition(const Eigen::Matrix2d& gram) {
  const double half_trace = 0.5 * gram.trace();
  const double det = gram.determinant();
  const double disc = std::sqrt(std::max(0.0, half_trace * half_trace - det));
  const double lambda_max = half_trace + disc;
  const double lambda_min = std::max(0.0, half_trace - disc);
  return lambda_max > 0.0 ? std::sqrt(lambda_min / lambda_max) : 0.0;
}

/// sigma_min / sigma_max of a matrix with D columns, from its D x D Gram
/// matrix (closed form for D = 2, a fixed-size eigen-solver otherwise).
template <int D>
double reciprocal_condition(const Eigen::Matrix<double, D, D>& gram) {
  if constexpr (D == 1) {
    return gram(0, 0) > 0.0 ? 1.0 : 0.0;
  } else {
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, D, D>> eig(gram, Eigen::EigenvaluesOnly);
    const double lambda_max = eig.eigenvalues()[D - 1];
    const double lambda_min = std::max(0.0, eig.eigenvalues()[0]);
    return lambda_max > 0.0 && std::isfinite(lambda_max) ? std::sqrt(lambda_min / lambda_max) : 0.0;
  }
}

/// Regularised upper incomplete gamma Q(a, x) (series / continued fraction).
inline double gamma_q(double a, double x) {
  if (x <= 0.0) return 1.0;
  const double log_prefix = -x + a * std::log(x) - std::lgamma(a);
  if (x < a + 1.0) {
    double term = 1.0 / a, sum = term;
    for (int n = 1; n < 1000; ++n) {
      term *= x / (a + n);
      sum += term;
      if (std::abs(term) < std::abs(sum) * 1e-16) break;
    }
    return 1.0 - sum * std::exp(log_prefix);
  }
  const double tiny = 1e-300;
  double b = x + 1.0 - a, c = 1.0 / tiny, d = 1.0 / b, h = d;
  for (int i = 1; i < 1000; ++i) {
    const double an = -i * (i - a);
    b += 2.0;
    d = an * d + b;
    if (std::abs(d) < tiny) d = tiny;
    c = b + an / c;
    if (std::abs(c) < tiny) c = tiny;
    d = 1.0 / d;
    const double delta = d * c;
    h *= delta;
    if (std::abs(delta - 1.0) < 1e-16) break;
  }
  return std::exp(log_prefix) * h;
}

/// x with P(chi^2_dof > x) = tail (bisection; start-up only).
inline double chi_square_quantile_upper(int dof, double tail) {
  if (dof <= 0) return 0.0;
  double lo = 0.0, hi = 10.0 * dof + 200.0;
  while (gamma_q(0.5 * dof, 0.5 * hi) > tail && hi < 1e7) hi *= 2.0;
  for (int i = 0; i < 200; ++i) {
    const double mid = 0.5 * (lo + hi);
    (gamma_q(0.5 * dof, 0.5 * mid) > tail ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

}  // namespace detail

}  // namespace ballchain
