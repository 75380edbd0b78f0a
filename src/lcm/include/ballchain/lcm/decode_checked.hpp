// SPDX-License-Identifier: BSD-3-Clause
// Decoding a received message without trusting it. lcm-gen's decoders
// resize each array to its count field before reading: a count of -1
// throws std::length_error out of the decoder (and out of LCM's dispatch,
// for a typed subscription). Any process on the multicast group can send
// anything, so every subscriber of ours decodes through these. Header-only
// on the generated headers (the replay fuzzer builds with them alone).
#pragma once

#include <exception>

#include "ballchain/io/frame_stream.hpp"
#include "ballchain/raw_field_t.hpp"
#include "ballchain/shape_t.hpp"
#include "ballchain/status_t.hpp"

namespace ballchain::lcm {

/// kUndecodable: not this type (size, fingerprint). kMalformed: the decoder
/// threw, or a count is beyond its limit (raw_field_t: num_sensors in
/// [0, io::kMaxSensors]; shape_t: num_balls in [0, kMaxBallsInMessage],
/// num_params in [0, kMaxParamsInMessage]).
enum class Decoded { kOk, kUndecodable, kMalformed };

/// kMaxBalls (checked in convert.cpp; this header has no Eigen).
inline constexpr int kMaxBallsInMessage = 128;
/// kMaxShapeParams (checked in convert.cpp).
inline constexpr int kMaxParamsInMessage = 12;

namespace detail {
template <typename Message, typename CountsOk>
Decoded decode_with(const void* data, int size, Message& out, CountsOk counts_ok) {
  try {
    if (out.decode(data, 0, size) < 0) return Decoded::kUndecodable;
  } catch (const std::exception&) {  // a negative count: the decoder's resize throws
    return Decoded::kMalformed;
  }
  return counts_ok(out) ? Decoded::kOk : Decoded::kMalformed;
}
}  // namespace detail

inline Decoded decode_checked(const void* data, int size, raw_field_t& out) {
  return detail::decode_with(data, size, out, [](const raw_field_t& m) {
    return m.num_sensors >= 0 && m.num_sensors <= io::kMaxSensors;
  });
}

inline Decoded decode_checked(const void* data, int size, shape_t& out) {
  return detail::decode_with(data, size, out, [](const shape_t& m) {
    return m.num_balls >= 0 && m.num_balls <= kMaxBallsInMessage && m.num_params >= 0 &&
           m.num_params <= kMaxParamsInMessage;
  });
}

inline Decoded decode_checked(const void* data, int size, status_t& out) {
  return detail::decode_with(data, size, out, [](const status_t&) { return true; });
}

}  // namespace ballchain::lcm
