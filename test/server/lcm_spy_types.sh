#!/usr/bin/env bash
# SPDX-License-Identifier: BSD-3-Clause
# ctest lcm_spy_decodes_the_channels: ballchain_sim + ballchain_server publish;
# SpyTypesCheck.java decodes every channel through lcm-spy's type database
# and our jar (and checks protocol 2's fields); scripts/print_shapes.py
# decodes SHAPE, RAW and STATUS. Run inside netns_run.sh.
#   lcm_spy_types.sh SIM SERVER SETUP JAR LCM_JAR JAVAC JAVA
set -euo pipefail
sim=$1 server=$2 setup=$3 jar=$4 lcm_jar=$5 javac=$6 java=$7
if [ -n "${BALLCHAIN_TEST_NO_MULTICAST:-}" ]; then echo "skipped: no multicast"; exit 0; fi
work=$(mktemp -d /tmp/ballchain_spy_XXXXXX)
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait || true; rm -rf "$work"; }
trap cleanup EXIT
url="udpm://239.255.76.67:7811?ttl=0"
"$javac" -nowarn -cp "$lcm_jar" -d "$work" "$(dirname "$0")/SpyTypesCheck.java"
"$sim" --setup "$setup" --rate-hz 200 --lcm-url "$url" --channel-prefix SPY_ --link "$work/board" >"$work/sim.out" 2>&1 &
pids+=($!)
for _ in $(seq 100); do [ -e "$work/board" ] && break; sleep 0.05; done
"$server" --setup "$setup" --device "$work/board" --lcm-url "$url" --channel-prefix SPY_ --status-period-s 0.2 \
  2>"$work/server.err" &
pids+=($!)
JDK_JAVA_OPTIONS=-XX:+IgnoreUnrecognizedVMOptions "$java" -Djava.net.preferIPv4Stack=true \
  -cp "$lcm_jar:$jar:$work" SpyTypesCheck "$url" SPY_ 20
# The Python example decodes the shape, raw and status streams too (without
# the lcm module).
if [ -n "${PRINT_SHAPES:-}" ] && command -v python3 >/dev/null; then
  timeout 20 python3 "$PRINT_SHAPES" --lcm-url "$url" --channel SPY_SHAPE --count 3 --types "$PYTHON_TYPES" |
    tee "$work/shape.out"
  # The shape model and its two parameters (gamma) ride in every SHAPE.
  grep -Eq "constant_curvature \[[-0-9.e]+ [-0-9.e]+\]" "$work/shape.out"
  timeout 20 python3 "$PRINT_SHAPES" --lcm-url "$url" --channel SPY_RAW --count 2 --types "$PYTHON_TYPES" |
    tee "$work/raw.out"
  grep -q "conversions ended (100 75 50 25) us before the frame closed" "$work/raw.out"
  timeout 20 python3 "$PRINT_SHAPES" --lcm-url "$url" --channel SPY_STATUS --count 1 --types "$PYTHON_TYPES" |
    tee "$work/status.out"
  grep -q "samples_saturated 0" "$work/status.out"
fi
