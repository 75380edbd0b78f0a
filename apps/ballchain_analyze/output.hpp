// SPDX-License-Identifier: BSD-3-Clause
#pragma once
// Result output of ballchain_analyze: one JSON object per line on stdout, or
// CSV (header from the first record; arrays flattened as key_0, key_1, ...).

#include <nlohmann/json.hpp>
#include <ostream>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace ballchain::analyze {

class RecordWriter {
 public:
  RecordWriter(std::ostream& out, bool csv) : out_(out), csv_(csv) {}
  void write(const nlohmann::ordered_json& record);

 private:
  std::ostream& out_;
  bool csv_;
  std::vector<std::string> columns_;
};

/// Eigen vector -> JSON array; matrix -> array of its columns (each a point
/// or a sensor's xyz) when `by_column`, else array of rows.
nlohmann::ordered_json to_json(const Eigen::VectorXd& v);
nlohmann::ordered_json to_json_columns(const Eigen::MatrixXd& m);
nlohmann::ordered_json to_json_rows(const Eigen::MatrixXd& m);

}  // namespace ballchain::analyze
