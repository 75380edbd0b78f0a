// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Labelled field data (docs/setup.md, "Field data"): CSV with the header
//   [t_s,]phi_deg,psi_deg,s0_x_T,s0_y_T,s0_z_T,...,s{m-1}_z_T
// one row per sample; t_s (optional column: the sample's time in seconds,
// increasing from row to row) for consecutive frames; phi_deg and psi_deg
// (the truth) may both be empty for unlabelled data; fields in each
// sensor's own frame, tesla (NaN: a missing reading).
//
// Reading is all-or-nothing: the first bad line throws FieldCsvError
// "FILE: line N: what", so callers never act on part of a file.

#include <Eigen/Core>
#include <cstddef>
#include <istream>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace ballchain {

struct FieldSample {
  /// The true shape, when labelled.
  std::optional<double> phi_deg, psi_deg;
  Eigen::VectorXd field_T;  // 3m channels
  /// Line number in the file it was read from (1-based; 0 when not read
  /// from a file), so callers can report "FILE: line N: ...".
  int line = 0;
  /// Time of the sample, seconds, when the file has a t_s column.
  std::optional<double> t_s;
  bool labelled() const { return phi_deg.has_value(); }
};

class FieldCsvError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The header line for m sensors (no newline), with or without the t_s column
/// and the label columns phi_deg, psi_deg (the constant-curvature model's shape:
/// a file without them is unlabelled, valid for estimate).
std::string field_csv_header(int num_sensors, bool with_time = false, bool with_labels = true);
/// The largest field data read (a file, or a stream such as stdin): 256 MiB,
/// some 25 minutes of four sensors at 500 Hz written at full precision.
inline constexpr std::size_t kMaxFieldCsvBytes = std::size_t{256} << 20;

/// Reads a whole file (a regular file, at most kMaxFieldCsvBytes); its
/// header must match num_sensors. Throws FieldCsvError.
std::vector<FieldSample> read_field_csv(const std::string& path, int num_sensors);
/// Same, from a stream; `source` names it in errors.
std::vector<FieldSample> read_field_csv(std::istream& in, const std::string& source, int num_sensors);
/// Writes samples with full precision (temporary file, then rename), with
/// the t_s column when the samples have times (all or none). Throws FieldCsvError.
void write_field_csv(const std::string& path, const std::vector<FieldSample>& samples, int num_sensors);

}  // namespace ballchain
