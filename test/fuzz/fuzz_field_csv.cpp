// SPDX-License-Identifier: BSD-3-Clause
// libFuzzer target: field CSV (read_field_csv from a stream) on arbitrary
// bytes. Invariants: no crash, no sanitizer report, no exception but
// FieldCsvError ("SOURCE: ..." on one line), every sample with 3 m channels,
// labels finite and given in pairs, times increasing, line numbers
// increasing. The first byte picks the sensor count (1..8). Seeds: generated
// by run_fuzz.cmake (a header, labelled and unlabelled rows, a t_s column).
//   fuzz_field_csv -runs=1000000 corpus_csv/      (docs/reliability.md)
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <sstream>
#include <string>

#include "ballchain/field_csv.hpp"

#define CHECK(cond)                \
  do {                             \
    if (!(cond)) __builtin_trap(); \
  } while (0)

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const int num_sensors = 1 + data[0] % 8;
  std::istringstream in(std::string(reinterpret_cast<const char*>(data) + 1, size - 1));
  try {
    const std::vector<ballchain::FieldSample> samples = ballchain::read_field_csv(in, "fuzz.csv", num_sensors);
    int last_line = 0;
    for (std::size_t k = 0; k < samples.size(); ++k) {
      const ballchain::FieldSample& s = samples[k];
      CHECK(s.field_T.size() == 3 * num_sensors);
      CHECK(s.phi_deg.has_value() == s.psi_deg.has_value());
      if (s.labelled()) CHECK(std::isfinite(*s.phi_deg) && std::isfinite(*s.psi_deg));
      if (s.t_s) CHECK(std::isfinite(*s.t_s) && (k == 0 || *s.t_s > *samples[k - 1].t_s));
      CHECK(s.line > last_line);
      last_line = s.line;
    }
  } catch (const ballchain::FieldCsvError& e) {
    const std::string what = e.what();
    if (std::getenv("FUZZ_PRINT") != nullptr) std::fprintf(stderr, "%s\n", what.c_str());  // to see a crash's line
    CHECK(what.rfind("fuzz.csv: ", 0) == 0);
    CHECK(what.find('\n') == std::string::npos);
  }
  return 0;
}
