// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// The physical and angular constants of ballchain, defined once.

namespace ballchain {

inline constexpr double kPi = 3.14159265358979323846;
/// mu0 / (4 pi) in T m / A (SI 2019: mu0 = 4 pi 1e-7 to 1e-10 relative).
inline constexpr double kMu0Over4Pi = 1e-7;
/// Vacuum permeability mu0 in T m / A.
inline constexpr double kMu0 = 4.0 * kPi * kMu0Over4Pi;

/// Radians per degree and degrees per radian: x_deg * kRadPerDeg is radians.
inline constexpr double kRadPerDeg = kPi / 180.0;
inline constexpr double kDegPerRad = 180.0 / kPi;

}  // namespace ballchain
