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

namespace ballchain {

template <typename T>
using Vector3 = Eigen::Matrix<T, 3, 1>;
template <typename T>
using Matrix3 = Eigen::Matrix<T, 3, 3>;

/// Dipole field B(r, m) in tesla. Optional outputs:
///   J_B_r (3x3) = dB/dr,  J_B_m (3x3) = dB/dm.
template <typename T>
Vector3<T> dipole_field_T(const Vector3<T>& r_m, const Vector3<T>& moment_Am2,
                          Matrix3<T>* J_B_r = nullptr, Matrix3<T>* J_B_m = nullptr) {
  using std::sqrt;
  const T r2 = r_m.squaredNorm();
  const T inv_r = T(1.0) / sqrt(r2);
  const T inv_r2 = inv_r * inv_r;
  const T inv_r3 = inv_r2 * inv_r;
  const T inv_r5 = inv_r3 * inv_r2;
  const T r_dot_m = r_m.dot(moment_Am2);
  const T c = T(kMu0Over4Pi);
  if (J_B_r != nullptr) {
    // d/dr: 3 ((r.m) I + r m^T + m r^T) / |r|^5 - 15 (r.m) r r^T / |r|^7
    *J_B_r = c * (T(3.0) * inv_r5 *
                      (r_dot_m * Matrix3<T>::Identity() + r_m * moment_Am2.transpose() +
                       moment_Am2 * r_m.transpose()) -
                  T(15.0) * r_dot_m * inv_r5 * inv_r2 * r_m * r_m.transpose());
  }
  if (J_B_m != nullptr) {
    *J_B_m = c * (T(3.0) * inv_r5 * r_m * r_m.transpose() - inv_r3 * Matrix3<T>::Identity());
  }
  return c * (T(3.0) * r_dot_m * inv_r5 * r_m - inv_r3 * moment_Am2);
}

/// The two directional derivatives the chain Jacobian needs, without forming
/// 3x3 matrices: returns B and writes dB = J_B_r dr + J_B_m dm for one
/// perturbation (dr, dm). J_B_m dm is the dipole field of moment dm.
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

/// J_B_r dr + J_B_m dm, scaled by 1/(mu0/4pi) (the caller multiplies once).
template <typename T>
inline Vector3<T> dipole_directional_unscaled(const DipoleTerms<T>& t, const Vector3<T>& r_m,
                                              const Vector3<T>& moment_Am2, const Vector3<T>& dr,
                                              const Vector3<T>& dm) {
  const T r_dot_dr = r_m.dot(dr);
  const T dr_dot_m = dr.dot(moment_Am2);
  const T r_dot_dm = r_m.dot(dm);
  // J_B_r dr
  const Vector3<T> from_r = T(3.0) * t.inv_r5 * (t.r_dot_m * dr + dr_dot_m * r_m + r_dot_dr * moment_Am2) -
                            T(15.0) * t.r_dot_m * r_dot_dr * t.inv_r5 * t.inv_r2 * r_m;
  // J_B_m dm
  const Vector3<T> from_m = T(3.0) * r_dot_dm * t.inv_r5 * r_m - t.inv_r3 * dm;
  return from_r + from_m;
}

}  // namespace ballchain
