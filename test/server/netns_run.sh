#!/bin/sh
# SPDX-License-Identifier: BSD-3-Clause
# Runs a test program where LCM's udpm works without touching the host's
# network: in a private network namespace with loopback up and multicast
# routed on it (needs root or unprivileged user namespaces). Elsewhere it
# runs the program as is if a multicast route exists, or tells it to skip.
if unshare -n true 2>/dev/null; then
  exec unshare -n sh -c 'ip link set lo up && ip route add 224.0.0.0/4 dev lo && exec "$@"' sh "$@"
fi
if unshare -rn true 2>/dev/null; then
  exec unshare -rn sh -c 'ip link set lo up && ip route add 224.0.0.0/4 dev lo && exec "$@"' sh "$@"
fi
if ip route get 239.255.76.67 >/dev/null 2>&1; then
  exec "$@"
fi
BALLCHAIN_TEST_NO_MULTICAST=1 exec "$@"
