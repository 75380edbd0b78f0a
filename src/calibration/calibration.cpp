// SPDX-License-Identifier: BSD-3-Clause
// Calibration: what the three calibrations share (labelled frames, the
// calibrated setup file). Each calibration has its own source: tare.cpp,
// region_gains.cpp, model_identification.cpp (the maths: calibration.hpp).

#include "ballchain/calibration.hpp"

#include "ballchain/atomic_file.hpp"
#include "labelled_frames.hpp"

namespace ballchain {
namespace detail {

std::vector<int> shape_index(const std::vector<LabelledFrame>& frames, std::vector<Eigen::Vector2d>* centres) {
  std::vector<int> index(frames.size());
  centres->clear();
  for (std::size_t f = 0; f < frames.size(); ++f) {
    int found = -1;
    for (std::size_t c = 0; c < centres->size() && found < 0; ++c) {
      if (((*centres)[c] - frames[f].gamma).norm() < kSameShapeRad) found = static_cast<int>(c);
    }
    if (found < 0) {
      found = static_cast<int>(centres->size());
      centres->push_back(frames[f].gamma);
    }
    index[f] = found;
  }
  return index;
}

void check_frames(const Setup& setup, const std::vector<LabelledFrame>& frames, const char* what) {
  if (frames.empty()) throw CalibrationError(std::string(what) + ": no labelled frames");
  for (std::size_t f = 0; f < frames.size(); ++f) {
    if (frames[f].field_T.size() != setup.num_channels()) {
      throw CalibrationError(std::string(what) + ": frame " + std::to_string(f) + " has " +
                             std::to_string(frames[f].field_T.size()) + " channels, the setup " +
                             std::to_string(setup.num_channels()));
    }
    if (!frames[f].gamma.allFinite()) throw CalibrationError(std::string(what) + ": frame " + std::to_string(f) + ": label not finite");
  }
}

}  // namespace detail

void write_calibrated_setup(const Setup& setup, const std::string& path) {
  validate_setup(setup, path);
  write_file_atomically(path, "# ballchain setup, written by ballchain calibration; see docs/setup.md\n" +
                                  setup_to_yaml(setup));
}

int count_distinct_shapes(const std::vector<LabelledFrame>& frames) {
  std::vector<Eigen::Vector2d> centres;
  detail::shape_index(frames, &centres);
  return static_cast<int>(centres.size());
}

}  // namespace ballchain
