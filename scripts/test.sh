#!/usr/bin/env bash
# SPDX-License-Identifier: BSD-3-Clause
# Command 2 of the README: install what is missing, build (Release), run
# every test; then the model suites again in Debug (assertions on: Eigen's
# and the library's own; the few statistical runs too slow unoptimised are
# left out, see the debug test preset). Extra arguments go to the Release
# ctest (e.g. -L simavr, -R Setup); BALLCHAIN_SKIP_DEBUG=1 skips the Debug pass,
# BALLCHAIN_SKIP_ASAN=1 the AddressSanitizer pass.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/deps.sh
cmake --preset release >/dev/null
cmake --build --preset release -j "$(nproc)"
ctest --preset release -j "$(nproc)" --timeout 600 "$@"
if [[ "${BALLCHAIN_SKIP_DEBUG:-0}" != 1 ]]; then
  cmake --preset debug >/dev/null
  cmake --build --preset debug -j "$(nproc)"
  ctest --preset debug -j "$(nproc)" --timeout 300
fi
# AddressSanitizer + UBSan on the suites that parse input and call libceres
# (the asan presets: EIGEN_MALLOC_ALREADY_ALIGNED=1, see its description).
if [[ "${BALLCHAIN_SKIP_ASAN:-0}" != 1 ]]; then
  cmake --preset asan >/dev/null
  cmake --build --preset asan -j "$(nproc)"
  ctest --preset asan -j "$(nproc)" --timeout 600
fi
