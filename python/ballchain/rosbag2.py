# SPDX-License-Identifier: BSD-3-Clause
"""Converts a recorded LCM log of ballchain_server into a ROS 2 bag.

    python -m ballchain.rosbag2 RUN.lcmlog OUT_DIR [--prefix BALLCHAIN_] [--setup FILE]

Standard messages only, so rviz2, Foxglove and `ros2 bag` read the bag with
no ballchain package:

  (channels of the server's --channel-prefix, default BALLCHAIN_)
  BALLCHAIN_RAW          /ballchain/<sensor>/field   sensor_msgs/msg/MagneticField, one topic per
                                                  sensor (frame ballchain_<sensor>); covariance
                                                  from --setup's noise, else zero (unknown)
  BALLCHAIN_SHAPE        /ballchain/balls            geometry_msgs/msg/PoseArray (frame world)
                      /ballchain/tip              geometry_msgs/msg/PoseWithCovarianceStamped:
                                                  position covariance = tip_cov_m2; orientation
                                                  not estimated (identity, variance 1e6 rad^2)
                      /ballchain/params           std_msgs/msg/Float64MultiArray: the shape
                                                  model's parameters, 2 x num_params row-major
                                                  (row "value", row "std": -1 when unknown);
                                                  dim[1].label is the model's id
  BALLCHAIN_SHAPE_FRAME  /ballchain/frame/balls, /ballchain/frame/tip, /ballchain/frame/params
  BALLCHAIN_TRUTH        /ballchain/truth/balls, /ballchain/truth/tip, /ballchain/truth/params
  BALLCHAIN_STATUS       /diagnostics                diagnostic_msgs/msg/DiagnosticArray: every
                                                  status_t counter as a key-value

Header stamps are the messages' own utime (the measurement time); the bag's
receive times are the log's. Shapes of status unknown covariance (-1 on the
diagonal) keep it: a consumer must not draw them. Needs `pip install
ballchain[ros]` (the rosbags and lcm packages). An event that cannot go
into the bag (it does not decode, its time does not fit a bag's, or the log
ends in the middle of it) is skipped and counted in the summary. Exit status
0, 1 when the log cannot be read or holds no ballchain channel, 2 on bad
arguments.
"""
import argparse
import math
import os
import shutil
import struct
import sys

import numpy as np

from ballchain.msg import raw_field_t, shape_t, status_t

ORIENTATION_VARIANCE_RAD2 = 1e6  # "not estimated"


def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_HUMBLE)


class _Messages:
    """ballchain messages -> ROS 2 message objects of one typestore."""

    def __init__(self, typestore, sensor_names, sensor_noise_T):
        self.ts = typestore
        self.sensor_names = sensor_names
        self.sensor_noise_T = sensor_noise_T
        t = typestore.types
        self.Time = t["builtin_interfaces/msg/Time"]
        self.Header = t["std_msgs/msg/Header"]
        self.Vector3 = t["geometry_msgs/msg/Vector3"]
        self.Point = t["geometry_msgs/msg/Point"]
        self.Quaternion = t["geometry_msgs/msg/Quaternion"]
        self.Pose = t["geometry_msgs/msg/Pose"]
        self.PoseArray = t["geometry_msgs/msg/PoseArray"]
        self.PoseWithCovariance = t["geometry_msgs/msg/PoseWithCovariance"]
        self.PoseWithCovarianceStamped = t["geometry_msgs/msg/PoseWithCovarianceStamped"]
        self.MagneticField = t["sensor_msgs/msg/MagneticField"]
        self.DiagnosticArray = t["diagnostic_msgs/msg/DiagnosticArray"]
        self.DiagnosticStatus = t["diagnostic_msgs/msg/DiagnosticStatus"]
        self.KeyValue = t["diagnostic_msgs/msg/KeyValue"]
        self.Float64MultiArray = t["std_msgs/msg/Float64MultiArray"]
        self.MultiArrayLayout = t["std_msgs/msg/MultiArrayLayout"]
        self.MultiArrayDimension = t["std_msgs/msg/MultiArrayDimension"]

    def header(self, utime, frame_id):
        sec, usec = divmod(int(utime), 1_000_000)
        return self.Header(stamp=self.Time(sec=sec, nanosec=usec * 1000), frame_id=frame_id)

    def sensor_name(self, j):
        return self.sensor_names[j] if j < len(self.sensor_names) else "s%d" % j

    def fields(self, raw):
        """(sensor name, MagneticField) per sensor with a reading."""
        out = []
        for j in range(raw.num_sensors):
            b = raw.field_T[j]
            if not all(math.isfinite(x) for x in b):
                continue  # a missing or saturated sensor: no message rather than NaN
            cov = np.zeros(9)
            if j < len(self.sensor_noise_T):
                cov[[0, 4, 8]] = np.square(self.sensor_noise_T[j])
            utime = raw.sample_utime[j] if raw.sample_utime[j] > 0 else raw.utime
            name = self.sensor_name(j)
            out.append((name, self.MagneticField(header=self.header(utime, "ballchain_" + name),
                                                 magnetic_field=self.Vector3(x=b[0], y=b[1], z=b[2]),
                                                 magnetic_field_covariance=cov)))
        return out

    def _pose(self, p):
        return self.Pose(position=self.Point(x=p[0], y=p[1], z=p[2]),
                         orientation=self.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))

    def balls(self, shape):
        return self.PoseArray(header=self.header(shape.utime, "world"),
                              poses=[self._pose(p) for p in shape.ball_m[:shape.num_balls]])

    def tip(self, shape):
        cov = np.zeros((6, 6))
        cov[:3, :3] = np.array(shape.tip_cov_m2)
        cov[3, 3] = cov[4, 4] = cov[5, 5] = ORIENTATION_VARIANCE_RAD2
        return self.PoseWithCovarianceStamped(
            header=self.header(shape.utime, "world"),
            pose=self.PoseWithCovariance(pose=self._pose(shape.tip_m), covariance=cov.ravel()))

    def params(self, shape):
        """The model's parameters and their standard deviations, 2 x n (no header: a
        Float64MultiArray has none; the bag's receive time is the log's)."""
        n = max(0, min(shape.num_params, len(shape.params), len(shape.params_std)))
        data = np.array(list(shape.params[:n]) + list(shape.params_std[:n]), dtype=np.float64)
        dims = [self.MultiArrayDimension(label="value,std", size=2, stride=2 * n),
                self.MultiArrayDimension(label=shape.model, size=n, stride=n)]
        return self.Float64MultiArray(layout=self.MultiArrayLayout(dim=dims, data_offset=0), data=data)

    def diagnostics(self, status):
        values = [self.KeyValue(key=name, value=str(getattr(status, name))) for name in status.__slots__]
        level = 0 if status.device_connected else 2  # OK / ERROR (diagnostic_msgs levels)
        message = "connected" if status.device_connected else "device not connected"
        return self.DiagnosticArray(
            header=self.header(status.utime, ""),
            status=[self.DiagnosticStatus(level=level, name="ballchain_server", message=message,
                                          hardware_id=status.device, values=values)])


# The summary's counts of skipped events, beside the topics' message counts.
UNDECODABLE = "(undecodable events)"
TIME_OUT_OF_RANGE = "(events with times out of a bag's range)"
TRUNCATED = "(truncated last event)"

# A bag's receive times are nanoseconds in SQLite's signed 64-bit INTEGER;
# before 1970 (negative) means nothing to a bag.
MAX_BAG_TIME_US = (2**63 - 1) // 1000


def _fits_a_bag(timestamp_us):
    return 0 <= timestamp_us <= MAX_BAG_TIME_US


def _count(counts, key):
    counts[key] = counts.get(key, 0) + 1


def _converters(msgs, prefix):
    """{LCM channel: data -> [(topic, ROS 2 message)]}, for the channels the bag takes."""
    def raw(data):
        return [("/ballchain/%s/field" % name, field) for name, field in msgs.fields(raw_field_t.decode(data))]

    def shape_to(base):
        def poses(data):
            shape = shape_t.decode(data)
            return [(base + "/balls", msgs.balls(shape)), (base + "/tip", msgs.tip(shape)),
                    (base + "/params", msgs.params(shape))]
        return poses

    def status(data):
        return [("/diagnostics", msgs.diagnostics(status_t.decode(data)))]

    # The server's convention (--channel-prefix): the prefix includes its underscore.
    return {prefix + "RAW": raw, prefix + "STATUS": status, prefix + "SHAPE": shape_to("/ballchain"),
            prefix + "SHAPE_FRAME": shape_to("/ballchain/frame"), prefix + "TRUTH": shape_to("/ballchain/truth")}


def _events(log, counts):
    """The log's events; bytes left after the last whole one are a last event cut short (counted).

    LCM's reader stops at such an event as at the end of the log, without a word."""
    end_of_last_event = 0
    for event in log:
        end_of_last_event = log.tell()
        yield event
    if end_of_last_event < log.size():
        _count(counts, TRUNCATED)


def convert(log_path, out_dir, prefix="BALLCHAIN_", setup=None):
    """Writes the bag; returns {topic or skipped kind: count}. ValueError for an unreadable log."""
    import lcm
    from rosbags.rosbag2 import Writer

    try:
        log = lcm.EventLog(log_path, "r")
    except (IOError, OSError, ValueError) as e:
        raise ValueError("%s: cannot open the LCM log (%s)" % (log_path, e))
    names = [s["name"] for s in setup.sensors] if setup is not None else []
    noise = [s["noise_T"] for s in setup.sensors] if setup is not None else []
    ts = _typestore()
    converters = _converters(_Messages(ts, names, noise), prefix)
    counts, connections = {}, {}
    writer = Writer(out_dir, version=8)
    writer.open()
    try:
        def write(topic, msg, timestamp_us):
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msg.__msgtype__, typestore=ts)
            writer.write(connections[topic], timestamp_us * 1000, ts.serialize_cdr(msg, msg.__msgtype__))
            _count(counts, topic)

        for event in _events(log, counts):
            to_messages = converters.get(event.channel)
            if to_messages is None:
                continue  # not a channel the bag takes
            if not _fits_a_bag(event.timestamp):
                _count(counts, TIME_OUT_OF_RANGE)
                continue
            try:
                for topic, msg in to_messages(event.data):
                    write(topic, msg, event.timestamp)
            except (ValueError, struct.error):  # not our type, or truncated
                _count(counts, UNDECODABLE)
    except (IOError, OSError) as e:
        raise ValueError("%s: not a readable LCM log (%s)" % (log_path, e))
    finally:
        writer.close()
        log.close()
    return counts


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m ballchain.rosbag2",
                                description="Converts a ballchain LCM log (RAW, SHAPE, STATUS) into a ROS 2 bag.")
    p.add_argument("log", help="the LCM log (lcm-logger's, or ballchain_server --log)")
    p.add_argument("out_dir", help="the bag folder to create (must not exist)")
    p.add_argument("--prefix", default="BALLCHAIN_",
                   help="channel prefix of the server, as its --channel-prefix (default BALLCHAIN_)")
    p.add_argument("--setup", help="setup file: sensor names and the field covariance from its noise")
    args = p.parse_args(argv)
    try:
        import lcm  # noqa: F401
        import rosbags  # noqa: F401
    except ImportError as e:
        sys.exit("ballchain.rosbag2: %s (pip install 'ballchain[ros]')" % e)
    if os.path.exists(args.out_dir):
        p.error("%s exists; the bag folder must be new" % args.out_dir)
    setup = None
    try:
        if args.setup:
            import ballchain
            setup = ballchain.load_setup(args.setup)
        counts = convert(args.log, args.out_dir, args.prefix, setup)
    except Exception as e:  # noqa: BLE001: one line, and no half-written bag left behind
        shutil.rmtree(args.out_dir, ignore_errors=True)  # ours: it did not exist before
        print("ballchain.rosbag2: %s" % e, file=sys.stderr)
        return 1
    if not any(topic.startswith("/") for topic in counts):
        shutil.rmtree(args.out_dir, ignore_errors=True)  # ours: it did not exist before
        print("ballchain.rosbag2: %s holds no %sRAW, %sSHAPE or %sSTATUS events"
              % (args.log, args.prefix, args.prefix, args.prefix),
              file=sys.stderr)
        return 1
    for topic in sorted(counts):
        print("%8d  %s" % (counts[topic], topic))
    return 0


if __name__ == "__main__":
    sys.exit(main())
