// SPDX-License-Identifier: BSD-3-Clause
#include "ballchain/field_csv.hpp"

#include "ballchain/atomic_file.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <utility>

namespace ballchain {
namespace {

std::vector<std::string> split(const std::string& line) {
  std::vector<std::string> cells;
  std::string cell;
  std::stringstream s(line);
  while (std::getline(s, cell, ',')) cells.push_back(cell);
  if (!line.empty() && line.back() == ',') cells.emplace_back();
  return cells;
}

// std::getline with a bound: a stream without line ends (stdin from
// /dev/zero) must not grow one line without limit.
bool read_line(std::istream& in, std::string& line, std::size_t max_bytes, bool* too_long) {
  line.clear();
  *too_long = false;
  std::streambuf* buf = in.rdbuf();
  if (buf == nullptr || !in.good()) return false;
  for (;;) {
    const int c = buf->sbumpc();
    if (c == std::char_traits<char>::eof()) {
      in.setstate(std::ios::eofbit);
      return !line.empty();
    }
    if (c == '\n') return true;
    if (line.size() >= max_bytes) {
      *too_long = true;
      return true;
    }
    line.push_back(static_cast<char>(c));
  }
}

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r");
  const auto e = s.find_last_not_of(" \t\r");
  return b == std::string::npos ? std::string() : s.substr(b, e - b + 1);
}

}  // namespace

std::string field_csv_header(int num_sensors, bool with_time, bool with_labels) {
  std::string header = with_time ? "t_s" : "";
  // The label columns are the constant-curvature model's (phi, psi).
  if (with_labels) header += header.empty() ? "phi_deg,psi_deg" : ",phi_deg,psi_deg";
  for (int j = 0; j < num_sensors; ++j) {
    for (const char* axis : {"x", "y", "z"}) {
      header += (header.empty() ? "s" : ",s") + std::to_string(j) + "_" + axis + "_T";
    }
  }
  return header;
}

std::vector<FieldSample> read_field_csv(const std::string& path, int num_sensors) {
  try {
    check_regular_file(path, kMaxFieldCsvBytes, "field data");
  } catch (const FileReadError& e) {
    throw FieldCsvError(e.what());
  }
  std::ifstream file(path);  // the stream reader bounds it again, should it grow
  if (!file) throw FieldCsvError(path + ": cannot open field data");
  return read_field_csv(file, path, num_sensors);
}

std::vector<FieldSample> read_field_csv(std::istream& file, const std::string& path, int num_sensors) {
  std::vector<std::string> columns;
  std::string line;
  int line_number = 0;
  auto fail = [&](const std::string& what) {
    throw FieldCsvError(path + ": line " + std::to_string(line_number) + ": " + what);
  };
  bool header_seen = false, with_time = false, with_labels = true;
  std::vector<FieldSample> samples;
  std::size_t bytes = 0;
  bool too_long = false;
  while (read_line(file, line, kMaxFieldCsvBytes - std::min(bytes, kMaxFieldCsvBytes), &too_long)) {
    ++line_number;
    // A stream (stdin) is bounded like a file: never an unbounded read.
    bytes += line.size() + 1;
    if (too_long || bytes > kMaxFieldCsvBytes) {
      fail("more than " + std::to_string(kMaxFieldCsvBytes) + " bytes of field data");
    }
    if (trim(line).empty() || line[0] == '#') continue;
    const std::vector<std::string> cells = split(line);
    if (!header_seen) {
      header_seen = true;
      // [t_s,][phi_deg,psi_deg,]s0_x_T,...: time and labels optional.
      bool matched = false;
      for (const bool time : {false, true}) {
        for (const bool labels : {true, false}) {
          if (!matched && trim(line) == field_csv_header(num_sensors, time, labels)) {
            matched = true;
            with_time = time;
            with_labels = labels;
          }
        }
      }
      if (!matched) {
        fail("header does not match the setup's " + std::to_string(num_sensors) + " sensors: expected '" +
             field_csv_header(num_sensors) + "' (optionally with a first column t_s, and without phi_deg,psi_deg)");
      }
      columns = split(field_csv_header(num_sensors, with_time, with_labels));
      continue;
    }
    if (cells.size() != columns.size()) {
      fail("expected " + std::to_string(columns.size()) + " columns, got " + std::to_string(cells.size()));
    }
    FieldSample sample;
    sample.line = line_number;
    sample.field_T.resize(3 * num_sensors);
    const std::size_t first_label = with_time ? 1 : 0;
    const std::size_t first_field = first_label + (with_labels ? 2 : 0);
    for (std::size_t c = 0; c < cells.size(); ++c) {
      const std::string cell = trim(cells[c]);
      const bool label = c >= first_label && c < first_field;  // phi_deg, psi_deg
      if (label && cell.empty()) continue;
      char* end = nullptr;
      errno = 0;
      const double value = std::strtod(cell.c_str(), &end);
      if (cell.empty() || end != cell.c_str() + cell.size() || errno == ERANGE) {
        fail("column " + columns[c] + ": not a number: '" + cell + "'");
      }
      if (c < first_field && !std::isfinite(value)) fail("column " + columns[c] + ": not finite");
      if (with_time && c == 0) {
        if (!samples.empty() && !(value > *samples.back().t_s)) fail("column t_s: not after the previous row's");
        sample.t_s = value;
      } else if (label && c == first_label) {
        sample.phi_deg = value;
      } else if (label) {
        sample.psi_deg = value;
      } else {
        sample.field_T[static_cast<Eigen::Index>(c - first_field)] = value;  // NaN allowed: a missing reading
      }
    }
    if (sample.phi_deg.has_value() != sample.psi_deg.has_value()) fail("give both phi_deg and psi_deg, or neither");
    samples.push_back(sample);
  }
  if (!header_seen) throw FieldCsvError(path + ": no header line (expected '" + field_csv_header(num_sensors) + "')");
  return samples;
}

void write_field_csv(const std::string& path, const std::vector<FieldSample>& samples, int num_sensors) {
  std::ostringstream out;
  out.precision(17);
  const bool with_time = !samples.empty() && samples.front().t_s.has_value();
  out << field_csv_header(num_sensors, with_time) << '\n';
  for (const FieldSample& s : samples) {
    if (s.field_T.size() != 3 * num_sensors) throw FieldCsvError(path + ": sample with wrong channel count");
    if (s.t_s.has_value() != with_time) throw FieldCsvError(path + ": give every sample a time, or none");
    if (with_time) out << *s.t_s << ',';
    if (s.labelled()) {
      out << *s.phi_deg << ',' << *s.psi_deg;
    } else {
      out << ',';
    }
    for (Eigen::Index i = 0; i < s.field_T.size(); ++i) out << ',' << s.field_T[i];
    out << '\n';
  }
  try {
    write_file_atomically(path, out.str());
  } catch (const FileWriteError& e) {
    throw FieldCsvError(e.what());
  }
}

}  // namespace ballchain
