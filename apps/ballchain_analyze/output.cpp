// SPDX-License-Identifier: BSD-3-Clause
#include "output.hpp"

#include <stdexcept>

namespace ballchain::analyze {
namespace {

void flatten(const nlohmann::ordered_json& value, const std::string& key, std::vector<std::pair<std::string, std::string>>& out) {
  if (value.is_array()) {
    for (std::size_t i = 0; i < value.size(); ++i) flatten(value[i], key + "_" + std::to_string(i), out);
  } else if (value.is_string()) {
    out.emplace_back(key, value.get<std::string>());
  } else {
    out.emplace_back(key, value.dump());
  }
}

}  // namespace

void RecordWriter::write(const nlohmann::ordered_json& record) {
  if (!csv_) {
    out_ << record.dump() << '\n';
    return;
  }
  std::vector<std::pair<std::string, std::string>> cells;
  for (const auto& item : record.items()) flatten(item.value(), item.key(), cells);
  if (columns_.empty()) {
    for (std::size_t i = 0; i < cells.size(); ++i) {
      columns_.push_back(cells[i].first);
      out_ << (i ? "," : "") << cells[i].first;
    }
    out_ << '\n';
  }
  // Rows keep the first record's columns; a missing cell stays empty.
  for (std::size_t c = 0; c < columns_.size(); ++c) {
    if (c) out_ << ',';
    for (const auto& cell : cells) {
      if (cell.first == columns_[c]) {
        out_ << cell.second;
        break;
      }
    }
  }
  out_ << '\n';
}

nlohmann::ordered_json to_json(const Eigen::VectorXd& v) {
  nlohmann::ordered_json a = nlohmann::ordered_json::array();
  for (int i = 0; i < v.size(); ++i) a.push_back(v[i]);
  return a;
}

nlohmann::ordered_json to_json_columns(const Eigen::MatrixXd& m) {
  nlohmann::ordered_json a = nlohmann::ordered_json::array();
  for (int c = 0; c < m.cols(); ++c) a.push_back(to_json(m.col(c)));
  return a;
}

nlohmann::ordered_json to_json_rows(const Eigen::MatrixXd& m) { return to_json_columns(m.transpose()); }

}  // namespace ballchain::analyze
