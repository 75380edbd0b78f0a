#!/usr/bin/env bash
# SPDX-License-Identifier: BSD-3-Clause
# Command 2 of the README: install what is missing, build (Release), run
# every test; then the model suites again in Debug (assertions on: Eigen's
# and the library's own; the few statistical runs too slow unoptimised are
# left out, see the debug test preset). Extra arguments go to the Release
# ctest (e.g. -L simavr, -R Setup); BALLCHAIN_SKIP_DEBUG=1 skips the Debug pass,
# BALLCHAIN_SKIP_ASAN=1 the AddressSanitizer pass, BALLCHAIN_SKIP_PYTHON=1 the
# Python package (pip install . into build/venv-python, then pytest).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/deps.sh
cmake --preset release >/dev/null
cmake --build --preset release -j "$(nproc)"
ctest --preset release -j "$(nproc)" --timeout 600 "$@"
# The Python package: built and installed as a user would (`pip install .`,
# without build isolation so that build/python is reused), then its tests
# (they compare with the C++ programs of build/release).
if [[ "${BALLCHAIN_SKIP_PYTHON:-0}" != 1 ]]; then
  venv=build/venv-python
  [[ -x $venv/bin/python ]] || python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r python/requirements-dev.txt
  "$venv/bin/pip" install --quiet --disable-pip-version-check --no-build-isolation \
    --config-settings=build-dir=build/python .
  (cd build && "venv-python/bin/python" -m pytest -q -p no:cacheprovider ../python/tests)
fi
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
