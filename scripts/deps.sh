#!/usr/bin/env bash
# SPDX-License-Identifier: BSD-3-Clause
# Installs the Debian packages ballchain needs, if any are missing.
# As root it runs apt-get; otherwise it names what is missing and stops.
# Usage: scripts/deps.sh            (build + tests + demo)
#        scripts/deps.sh -h|--help  (this text; installs nothing)
# Exit status: 0 when nothing is missing (or all was installed), 1 when
# packages are missing and this is not root, 2 on an unknown option.
set -euo pipefail

case "${1:-}" in
  "") ;;
  -h|--help) awk 'NR == 1 || /SPDX-License-Identifier/ { next } /^#/ { sub(/^# ?/, ""); print; next } { exit }' "$0"; exit 0 ;;
  *) echo "deps.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
esac

packages=(
  # build and core library
  cmake ninja-build g++ pkg-config
  libeigen3-dev libceres-dev libyaml-cpp-dev
  libcli11-dev nlohmann-json3-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  # host I/O and LCM (Debian's LCM 1.3.1 needs glib for pkg-config)
  liblcm-dev liblcm-bin liblcm-java libglib2.0-dev libjchart2d-java
  # firmware build and the emulated board
  arduino-mk arduino-core-avr gcc-avr avr-libc simavr libsimavr-dev
  # fuzzing (clang's libFuzzer) and python for scripts
  clang libclang-rt-14-dev python3 python3-venv iproute2 util-linux
  # the browser view's test (headless; Node.js >= 20 with npm: docs/view.md)
  chromium
)

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "ballchain needs these Debian packages: ${missing[*]}" >&2
  echo "install them with: sudo apt-get install ${missing[*]}" >&2
  exit 1
fi
echo "installing: ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq "${missing[@]}" >/dev/null
