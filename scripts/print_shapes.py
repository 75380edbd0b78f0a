#!/usr/bin/env python3
# SPDX-License-Identifier: BSD-3-Clause
"""Prints the shape estimates of ballchain_server (channel BALLCHAIN_SHAPE).

A short example of an LCM subscriber in Python, with the messages of
`ballchain.msg`: from the Python package (`pip install .`) when installed,
else the ones lcm-gen writes into the build tree
(build/release/src/lcm/gen/python/ballchain/msg, see --types).
A channel whose name ends in RAW or STATUS is decoded as raw_field_t
(sequence, per-sensor status, 6 = saturated, 7 = no sample, and how long
before the frame's close each conversion ended) or status_t (counters,
samples_saturated). A shape's latency runs from its measurement (utime: the
end of conversion of the sensors used, board clock mapped to host time) to
its publication.

Debian has no python3-lcm package; `pip install lcm` provides the `lcm`
module, and with it this script uses lcm.LCM. Without it the script
receives LCM's UDP multicast itself: a message shorter than ~1.4 kB
(shape_t is ~0.4 kB) is one datagram, "LC02", a sequence number, the
channel name, NUL, then the encoded message.

  scripts/print_shapes.py [--lcm-url udpm://239.255.76.67:7667?ttl=0]
                          [--channel BALLCHAIN_SHAPE] [--rate-hz 5] [--count N]
"""
import argparse
import math
import os
import socket
import struct
import sys
import time
from urllib.parse import urlparse, parse_qs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--lcm-url", default=os.environ.get("LCM_DEFAULT_URL", "udpm://239.255.76.67:7667?ttl=0"))
    p.add_argument("--channel", default="BALLCHAIN_SHAPE")
    p.add_argument("--rate-hz", type=float, default=5.0, help="at most this many lines per second (0: every message)")
    p.add_argument("--count", type=int, default=0, help="exit after printing this many lines")
    p.add_argument("--types", default=os.path.join(ROOT, "build/release/src/lcm/gen/python"),
                   help="directory holding ballchain/msg, used when the ballchain package is not installed")
    args = p.parse_args()
    sys.path.append(args.types)  # after site-packages: an installed ballchain package wins
    try:
        from ballchain.msg import raw_field_t, shape_t, status_t
    except ImportError:
        sys.exit("print_shapes.py: no generated types in %s (build first: cmake --preset release && "
                 "cmake --build --preset release, or pass --types)" % args.types)

    state = {"printed": 0, "last": 0.0}

    def line(msg):
        if args.channel.endswith("RAW"):
            before_close = " ".join("%d" % (msg.board_utime - t) for t in msg.sample_utime)
            return ("seq %8d  sensors %d  status %s  conversions ended (%s) us before the frame closed"
                    % (msg.seq, msg.num_sensors, list(msg.sensor_status), before_close))
        if args.channel.endswith("STATUS"):
            return ("connected %d  frames_ok %d  rejected %d (bad CRC %d)  malformed %d  dropped %d  "
                    "samples_saturated %d  %.0f frames/s  latency p50 %.0f us max %.0f us"
                    % (msg.device_connected, msg.frames_ok, msg.frames_rejected, msg.frames_bad_crc,
                       msg.frames_malformed, msg.frames_dropped,
                       msg.samples_saturated, msg.frame_rate_hz, msg.latency_p50_us, msg.latency_max_us))
        params = " ".join("%.4g" % p for p in msg.params)
        return ("seq %8d  phi %7.1f deg  psi %6.1f deg  tip (%6.1f, %6.1f, %6.1f) mm  status %d  latency %4d us"
                "  %s [%s]"
                % (msg.seq, math.degrees(msg.phi_rad), math.degrees(msg.psi_rad),
                   1e3 * msg.tip_m[0], 1e3 * msg.tip_m[1], 1e3 * msg.tip_m[2], msg.status, msg.latency_us,
                   msg.model, params))

    msg_type = raw_field_t if args.channel.endswith("RAW") else (
        status_t if args.channel.endswith("STATUS") else shape_t)

    def on_shape(data):
        msg = msg_type.decode(data)
        now = time.monotonic()
        if args.rate_hz > 0 and now - state["last"] < 1.0 / args.rate_hz:
            return
        state["last"] = now
        print(line(msg), flush=True)
        state["printed"] += 1

    def done():
        return args.count > 0 and state["printed"] >= args.count

    try:
        import lcm  # the official binding, when installed
        lc = lcm.LCM(args.lcm_url)
        lc.subscribe(args.channel, lambda channel, data: on_shape(data))
        while not done():
            lc.handle_timeout(100)
        return
    except ImportError:
        pass

    url = urlparse(args.lcm_url)
    if url.scheme != "udpm":
        sys.exit("print_shapes.py: without the lcm module only udpm:// URLs work (got %s)" % args.lcm_url)
    group, port = url.hostname or "239.255.76.67", url.port or 7667
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    if hasattr(socket, "SO_REUSEPORT"):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    sock.bind(("", port))
    mreq = struct.pack("4s4s", socket.inet_aton(group), socket.inet_aton("0.0.0.0"))
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
    want = args.channel.encode()
    while not done():
        packet = sock.recv(65536)
        if len(packet) < 8 or packet[:4] != b"LC02":  # "LC03" = fragments of a long message: not needed here
            continue
        end = packet.find(b"\0", 8)
        if end < 0 or packet[8:end] != want:
            continue
        on_shape(packet[end + 1:])


if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:
        pass
