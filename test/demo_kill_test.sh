#!/usr/bin/env bash
# SPDX-License-Identifier: BSD-3-Clause
# scripts/demo.sh --seconds 12, killed with SIGKILL once it streams: every
# program it started (sim, server, monitor) must be gone within 2 s, not run
# on for ever (the deadline lived only in the script).
# Usage: demo_kill_test.sh PATH/TO/demo.sh
set -euo pipefail
demo=$1
out=$(mktemp)
trap 'rm -f "$out"' EXIT
"$demo" --seconds 12 >"$out" 2>&1 &
pid=$!
for _ in $(seq 600); do
  grep -q '^demo: setup' "$out" && break
  kill -0 "$pid" 2>/dev/null || { cat "$out"; echo "demo_kill_test: the demo exited early" >&2; exit 1; }
  sleep 0.1
done
grep -q '^demo: setup' "$out" || { cat "$out"; echo "demo_kill_test: the demo did not start" >&2; exit 1; }
children=$(pgrep -P "$pid" | tr '\n' ' ')
[ -n "$children" ] || { echo "demo_kill_test: the demo has no child processes" >&2; exit 1; }
echo "demo pid $pid, children: $children"
kill -KILL "$pid"
wait "$pid" 2>/dev/null || true
for _ in $(seq 20); do
  alive=""
  for c in $children; do kill -0 "$c" 2>/dev/null && alive+="$c ($(cat /proc/$c/comm 2>/dev/null)) "; done
  [ -z "$alive" ] && { echo "demo_kill_test: every child gone after SIGKILL"; exit 0; }
  sleep 0.1
done
echo "demo_kill_test: still running 2 s after the demo was killed: $alive" >&2
for c in $children; do kill -KILL "$c" 2>/dev/null || true; done
exit 1
