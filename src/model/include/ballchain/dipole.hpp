// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Field of a point magnetic dipole, and its derivatives.
//
// The outside field of a uniformly magnetised sphere is exactly this field,
// so for ideal balls the model is exact. Templated on the scalar so the same
// code runs on double and on ceres::Jet. No allocation.
//
//   B(r, m) = mu0/(4 pi) * ( 3 r (r . m) / |r|^5 - m / |r|^3 )
//
// with r = (field point) - (dipole centre), in metres, m in A m^2, B in T.

#include <Eigen/Core>
#include <cmath>

#include "ballchain/constants.hpp"
#include "ballchain/optional_jacobian.hpp"

namespace ballchain {

template <typename T>
using Vector3 = Eigen::Matrix<T, 3, 1>;
template <typename T>
using Matrix3 = Eigen::Matrix<T, 3, 3>;

/// The quantities the field and its derivatives share.
template <typename T>
struct DipoleTerms {
  T inv_r2, inv_r3, inv_r5, r_dot_m;
};

template <typename T>
inline DipoleTerms<T> dipole_terms(const Vector3<T>& r_m, const Vector3<T>& moment_Am2) {
  using std::sqrt;
  DipoleTerms<T> t;
  const T inv_r = T(1.0) / sqrt(r_m.squaredNorm());
  t.inv_r2 = inv_r * inv_r;
  t.inv_r3 = t.inv_r2 * inv_r;
  t.inv_r5 = t.inv_r3 * t.inv_r2;
  t.r_dot_m = r_m.dot(moment_Am2);
  return t;
}

// The one dipole kernel: dipole_field_T and the chain's FieldModel both use
// these two, so the tests of dipole_field_T (magpylib, finite differences,
// Jets) check the code the model runs. Unscaled: the caller multiplies by
// mu0/(4 pi) once.

/// 3 r (r.m) / |r|^5 - m / |r|^3.
template <typename T>
inline Vector3<T> dipole_field_unscaled(const DipoleTerms<T>& t, const Vector3<T>& r_m, const Vector3<T>& moment_Am2) {
  return (T(3.0) * t.r_dot_m * t.inv_r5) * r_m - t.inv_r3 * moment_Am2;
}

/// dB += J_B_r V + J_B_m W for K perturbations at once (V, W: 3 x K, the
/// columns' dr and dm), without forming J_B_r or J_B_m:
///   r [3 (m.V + r.W) / r^5 - 15 (r.m)(r.V) / r^7] + m [3 (r.V) / r^5]
///   + V [3 (r.m) / r^5] - W / r^3
/// (J_B_r = 3 ((r.m) I + r m^T + m r^T) / r^5 - 15 (r.m) r r^T / r^7,
///  J_B_m = 3 r r^T / r^5 - I / r^3). With K = 2 and row-major 3 x 2
/// matrices each line is one 2-wide SIMD operation.
template <typename T, typename DerivedV, typename DerivedW, typename DerivedOut>
inline void add_dipole_jacobian_unscaled(const DipoleTerms<T>& t, const Vector3<T>& r_m, const Vector3<T>& moment_Am2,
                                         const Eigen::MatrixBase<DerivedV>& V, const Eigen::MatrixBase<DerivedW>& W,
                                         Eigen::MatrixBase<DerivedOut>& dB) {
  constexpr int K = DerivedV::ColsAtCompileTime;
  const T three_rm_r5 = T(3.0) * t.r_dot_m * t.inv_r5;
  const Eigen::Matrix<T, 1, K> r_dot_V = r_m.transpose() * V;
  const Eigen::Matrix<T, 1, K> along_r = T(3.0) * t.inv_r5 * (moment_Am2.transpose() * V + r_m.transpose() * W) -
                                         (T(5.0) * three_rm_r5 * t.inv_r2) * r_dot_V;
  dB.noalias() += r_m * along_r + (T(3.0) * t.inv_r5 * moment_Am2) * r_dot_V;
  dB += three_rm_r5 * V - t.inv_r3 * W;
}

/// Dipole field B(r, m) in tesla. Optional outputs (OptionalJacobian):
///   J_B_r (3x3) = dB/dr,  J_B_m (3x3) = dB/dm.
template <typename T>
Vector3<T> dipole_field_T(const Vector3<T>& r_m, const Vector3<T>& moment_Am2,
                          OptionalJacobian<3, 3, typename detail::NonDeduced<T>::type> J_B_r = {},
                          OptionalJacobian<3, 3, typename detail::NonDeduced<T>::type> J_B_m = {}) {
  const DipoleTerms<T> t = dipole_terms(r_m, moment_Am2);
  const T c = T(kMu0Over4Pi);
  const Matrix3<T> I = Matrix3<T>::Identity(), O = Matrix3<T>::Zero();
  if (J_B_r) {
    Matrix3<T> J = O;
    add_dipole_jacobian_unscaled(t, r_m, moment_Am2, I, O, J);
    J_B_r.prepare(3, 3) = c * J;
  }
  if (J_B_m) {
    Matrix3<T> J = O;
    add_dipole_jacobian_unscaled(t, r_m, moment_Am2, O, I, J);
    J_B_m.prepare(3, 3) = c * J;
  }
  return c * dipole_field_unscaled(t, r_m, moment_Am2);
}

}  // namespace ballchain
