// SPDX-License-Identifier: BSD-3-Clause
// libFuzzer target: setup YAML (parse_setup) on arbitrary text. Invariants:
// no crash, no sanitizer report, no exception but SetupError (one line,
// naming the source), and a Setup that is accepted writes YAML that reads
// back to the same YAML. Seeds: calib/*.yaml (run_fuzz.cmake).
//   fuzz_setup_yaml -runs=1000000 corpus_setup/      (docs/reliability.md)
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "ballchain/setup.hpp"

#define CHECK(cond)                \
  do {                             \
    if (!(cond)) __builtin_trap(); \
  } while (0)

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size > 64 * 1024) return 0;  // setup files are a few kB; bigger inputs only slow the search
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const ballchain::Setup setup = ballchain::parse_setup(text, "fuzz.yaml");
    const std::string yaml = ballchain::setup_to_yaml(setup);
    CHECK(ballchain::setup_to_yaml(ballchain::parse_setup(yaml, "again.yaml")) == yaml);
  } catch (const ballchain::SetupError& e) {
    const std::string what = e.what();
    if (std::getenv("FUZZ_PRINT") != nullptr) std::fprintf(stderr, "%s\n", what.c_str());  // to see a crash's line
    CHECK(what.rfind("fuzz.yaml: ", 0) == 0);
    CHECK(what.find('\n') == std::string::npos);
  }
  // Anything else thrown escapes: libFuzzer reports it as a crash.
  return 0;
}
