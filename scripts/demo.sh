#!/usr/bin/env bash
# SPDX-License-Identifier: BSD-3-Clause
# Command 1 of the README: the live demo. Installs what is missing
# (scripts/deps.sh), builds (cmake --preset release), starts a simulated
# sensor board (ballchain_sim, on a pty) and ballchain_server, and shows the
# live estimates against the simulated truth until Ctrl-C.
#
#   scripts/demo.sh                          simulated board (forward model), 500 frames/s
#   scripts/demo.sh --simavr                 the real firmware ELF in simavr (no truth shown)
#   scripts/demo.sh --device /dev/ttyACM0    a real board (no truth shown)
#   scripts/demo.sh --view                   and the 3D view in the browser: prints view: http://127.0.0.1:PORT/
#   options: --setup FILE  --rate-hz R  --noise-uT S (default 3: the datasheet x, y noise)  --baud N
#            --seconds S (stop after S seconds; --duration-s S is the same)  --view-port N (default 8090)
#            --host-network (use this machine's network instead of a private namespace)
#
# LCM traffic stays on this machine: as root (or with unprivileged user
# namespaces) the demo runs in a private network namespace with multicast
# routed on loopback; otherwise it uses LCM's udpm with ttl=0 and needs a
# multicast route (docs/host.md). The view's TCP port is bound here, in this
# machine's namespace, and handed to ballchain_view inside the private one
# (--listen-fd), so this machine's browser reaches the page (docs/view.md).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

setup=calib/paper_config_I.yaml
device="" simavr=0 rate_hz=500 noise_uT=3 baud=1000000 duration_s=0 host_network=0 view=0 view_port=8090
while [ $# -gt 0 ]; do
  case "$1" in
    --device) device="$2"; shift 2 ;;
    --simavr) simavr=1; shift ;;
    --setup) setup="$2"; shift 2 ;;
    --rate-hz) rate_hz="$2"; shift 2 ;;
    --noise-uT) noise_uT="$2"; shift 2 ;;
    --baud) baud="$2"; shift 2 ;;
    --duration-s|--seconds) duration_s="$2"; shift 2 ;;
    --view) view=1; shift ;;
    --view-port) view_port="$2"; shift 2 ;;
    --host-network) host_network=1; shift ;;
    -h|--help) awk 'NR == 1 || /SPDX-License-Identifier/ { next } /^#/ { sub(/^# ?/, ""); print; next } { exit }' "$0"; exit 0 ;;
    *) echo "demo.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
bin=build/release

if [ -z "${BALLCHAIN_DEMO_IN_NETNS:-}" ]; then
  scripts/deps.sh
  echo "demo: building (cmake --preset release) ..." >&2
  cmake --preset release >/dev/null
  targets=(ballchain_server ballchain_sim ballchain_monitor)
  programs=(apps/ballchain_server/ballchain_server apps/ballchain_sim/ballchain_sim apps/ballchain_server/ballchain_monitor)
  [ "$simavr" = 1 ] && targets+=(ballchain_simavr_board)
  [ "$view" = 1 ] && targets+=(ballchain_view) && programs+=(apps/ballchain_view/ballchain_view)
  cmake --build --preset release -j 2 --target "${targets[@]}" >/dev/null
  for t in "${programs[@]}"; do
    if [ ! -x "$bin/$t" ]; then
      echo "demo.sh: $bin/$t was not built (are LCM and npm installed? see the cmake output)" >&2
      exit 1
    fi
  done
  # A private network namespace: multicast on loopback only, nothing leaves
  # the machine, no route needed. Re-run this script inside it.
  if [ "$host_network" = 0 ]; then
    for ns in "unshare -n" "unshare -rn"; do
      if $ns true 2>/dev/null; then
        export BALLCHAIN_DEMO_IN_NETNS=1
        # (Appended with if: an array assignment with $(false) in it fails under set -e.)
        netns_demo=($ns bash -c 'ip link set lo up && ip route add 224.0.0.0/4 dev lo && exec "$0" "$@"'
          "$0" --setup "$setup" --rate-hz "$rate_hz" --noise-uT "$noise_uT" --baud "$baud"
          --duration-s "$duration_s" ${device:+--device "$device"})
        if [ "$simavr" = 1 ]; then netns_demo+=(--simavr); fi
        if [ "$view" = 1 ]; then netns_demo+=(--view); fi
        if [ "$view" = 1 ]; then
          # Bind the page's port in this namespace, keep the socket open
          # across exec (BALLCHAIN_VIEW_FD) and enter the private one.
          exec python3 -c 'import os, socket, sys
s = socket.socket()
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
try:
    s.bind(("127.0.0.1", int(sys.argv[1])))
except OSError as e:
    sys.exit("demo.sh: 127.0.0.1:%s: %s (choose another port with --view-port)" % (sys.argv[1], e.strerror))
s.listen(16)
os.set_inheritable(s.fileno(), True)
os.environ["BALLCHAIN_VIEW_FD"] = str(s.fileno())
os.execvp(sys.argv[2], sys.argv[2:])' "$view_port" "${netns_demo[@]}"
        fi
        exec "${netns_demo[@]}"
      fi
    done
  fi
  if ! ip route get 239.255.76.67 >/dev/null 2>&1; then
    echo "demo.sh: no multicast route for LCM and no network namespace available;" >&2
    echo "  add one with: sudo ip route add 224.0.0.0/4 dev lo   (docs/host.md)" >&2
    exit 1
  fi
fi

lcm_url="udpm://239.255.76.67:7667?ttl=0"
work=$(mktemp -d /tmp/ballchain_demo_XXXXXX)
pids=()
# Every program dies with this script, also when it is killed without a
# chance to clean up (SIGKILL): the kernel sends each a SIGTERM when its
# parent exits (util-linux's setpriv, PR_SET_PDEATHSIG).
child=()
if command -v setpriv >/dev/null 2>&1; then child=(setpriv --pdeathsig TERM --); fi
cleanup() {
  trap - INT TERM EXIT
  for pid in "${pids[@]}"; do kill -TERM "$pid" 2>/dev/null || true; done
  for pid in "${pids[@]}"; do wait "$pid" 2>/dev/null || true; done
  [ -s "$work/server.err" ] && grep "stopped:" "$work/server.err" | sed 's/^/demo: /' >&2 || true
  rm -rf "$work"
}
trap cleanup EXIT
trap 'exit 0' INT TERM

# wait_for_pty FILE: the first line of a board's stdout is `pty: PATH`.
wait_for_pty() {
  for _ in $(seq 100); do
    if grep -q '^pty: ' "$1" 2>/dev/null; then sed -n 's/^pty: //p' "$1" | head -1; return 0; fi
    sleep 0.05
  done
  echo "demo.sh: the simulated board did not start:" >&2; cat "$work"/*.err >&2; return 1
}

# The view first, so the page's socket (BALLCHAIN_VIEW_FD) can be closed
# here before the other programs start and would inherit it.
if [ "$view" = 1 ]; then
  listen=(--port "$view_port")
  [ -n "${BALLCHAIN_VIEW_FD:-}" ] && listen=(--listen-fd "$BALLCHAIN_VIEW_FD")
  "${child[@]}" "$bin/apps/ballchain_view/ballchain_view" --setup "$setup" --lcm-url "$lcm_url" "${listen[@]}" \
    >"$work/view.out" 2>"$work/view.err" &
  pids+=($!)
  [ -n "${BALLCHAIN_VIEW_FD:-}" ] && eval "exec ${BALLCHAIN_VIEW_FD}<&-"
  for _ in $(seq 100); do grep -q '^view: ' "$work/view.out" 2>/dev/null && break; sleep 0.05; done
  if ! grep -q '^view: ' "$work/view.out"; then
    echo "demo.sh: ballchain_view did not start:" >&2; cat "$work/view.err" >&2; exit 1
  fi
fi

what="a real board on $device"
if [ -z "$device" ] && [ "$simavr" = 1 ]; then
  "${child[@]}" "$bin/apps/ballchain_simavr_board/ballchain_simavr_board" --setup "$setup" --trajectory sweep --noise-uT "$noise_uT" \
    >"$work/board.out" 2>"$work/board.err" &
  pids+=($!)
  device=$(wait_for_pty "$work/board.out")
  what="the firmware in simavr on $device (its truth is not published)"
elif [ -z "$device" ]; then
  "${child[@]}" "$bin/apps/ballchain_sim/ballchain_sim" --setup "$setup" --rate-hz "$rate_hz" --trajectory sweep \
    --noise-uT "$noise_uT" --lcm-url "$lcm_url" --link "$work/board" >"$work/board.out" 2>"$work/board.err" &
  pids+=($!)
  wait_for_pty "$work/board.out" >/dev/null
  device="$work/board"
  what="ballchain_sim at $rate_hz frames/s, ${noise_uT} uT noise, on $(wait_for_pty "$work/board.out")"
fi
# SHAPE: the tracking filter; SHAPE_FRAME: the per-frame estimate beside it
# (the monitor shows both errors).
"${child[@]}" "$bin/apps/ballchain_server/ballchain_server" --setup "$setup" --device "$device" --baud "$baud" \
  --lcm-url "$lcm_url" --per-frame-channel 2>"$work/server.err" &
pids+=($!)
sleep 0.3
if ! kill -0 "${pids[-1]}" 2>/dev/null; then
  echo "demo.sh: ballchain_server did not start:" >&2; cat "$work/server.err" >&2; exit 1
fi
echo "demo: $what -> ballchain_server -> LCM (${BALLCHAIN_DEMO_IN_NETNS:+private network namespace, }$lcm_url)"
echo "demo: setup $setup; Ctrl-C stops everything$([ "$duration_s" != 0 ] && echo " (or after $duration_s s)")"
[ "$view" = 1 ] && grep '^view: ' "$work/view.out"
"${child[@]}" "$bin/apps/ballchain_server/ballchain_monitor" --setup "$setup" --lcm-url "$lcm_url" --duration-s "$duration_s" &
pids+=($!)
wait "${pids[-1]}" || true
