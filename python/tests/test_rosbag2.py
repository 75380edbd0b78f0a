# SPDX-License-Identifier: BSD-3-Clause
"""python -m ballchain.rosbag2: an LCM log (written by LCM's own EventLog, with
the server's messages) to a ROS 2 bag, read back with rosbags."""
import os
import subprocess
import sys

import numpy as np
import pytest

import ballchain as bc
from ballchain.msg import raw_field_t, shape_t, status_t

lcm = pytest.importorskip("lcm")
pytest.importorskip("rosbags")
from rosbags.rosbag2 import Reader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

T0_US = 1_765_000_000_000_000


def shape_message(model, gamma, seq, utime):
    m = shape_t()
    m.utime, m.seq = utime, seq
    m.gamma = list(gamma)
    m.phi_rad, m.psi_rad = bc.phi_psi_from_gamma(gamma)
    m.tip_m = list(model.tip(gamma))
    balls = model.balls(gamma)
    m.num_balls, m.ball_m = len(balls), balls.tolist()
    m.tip_cov_m2 = (np.diag([1.0, 2.0, 3.0]) * 1e-8).tolist()
    m.model, m.num_params = "constant_curvature", 2
    m.params, m.params_std, m.params_rate = list(gamma), [1e-3, -1.0], [0.0, 0.0]
    return m


@pytest.fixture
def recorded_log(tmp_path, setup_I):
    """100 frames: RAW (sensor 2 missing in frame 5), SHAPE, TRUTH; STATUS once."""
    model = bc.FieldModel(setup_I)
    path = str(tmp_path / "run.lcmlog")
    log = lcm.EventLog(path, "w")
    for k in range(100):
        utime = T0_US + 2000 * k
        gamma = bc.gamma_from_phi_psi(0.5, 0.01 * k)
        raw = raw_field_t()
        raw.utime, raw.board_utime, raw.seq, raw.num_sensors = utime, 2000 * k, k, 4
        q = model.field(gamma).reshape(4, 3)
        if k == 5:
            q[2] = np.nan
        raw.field_T = q.tolist()
        raw.sensor_status = [7 if (k == 5 and j == 2) else 0 for j in range(4)]
        raw.sample_utime = [utime - 100 * j for j in range(4)]
        log.write_event(utime + 50, "BALLCHAIN_RAW", raw.encode())
        log.write_event(utime + 80, "BALLCHAIN_SHAPE", shape_message(model, gamma, k, utime).encode())
        log.write_event(utime + 90, "BALLCHAIN_TRUTH", shape_message(model, gamma, k, utime).encode())
    status = status_t()
    status.utime, status.device_connected, status.device, status.frames_ok = T0_US, True, "/dev/pts/3", 100
    log.write_event(T0_US + 200000, "BALLCHAIN_STATUS", status.encode())
    log.write_event(T0_US + 200001, "SOMETHING_ELSE", b"ignored")
    log.write_event(T0_US + 200002, "BALLCHAIN_SHAPE", shape_message(model, [0.0, 0.0], 0, T0_US).encode()[:20])
    log.close()
    return path, model


def run_module(*args):
    return subprocess.run([sys.executable, "-m", "ballchain.rosbag2", *args], capture_output=True, text=True)


def write_log(path, events):
    """An LCM log of (receive time us, channel, data) events; returns its path."""
    log = lcm.EventLog(str(path), "w")
    for utime, channel, data in events:
        log.write_event(utime, channel, data)
    log.close()
    return str(path)


def shape_events(model, count):
    """count SHAPE events, 2 ms apart: (receive time us, channel, data)."""
    return [(T0_US + 2000 * k + 80, "BALLCHAIN_SHAPE",
             shape_message(model, bc.gamma_from_phi_psi(0.5, 0.1 * k), k, T0_US + 2000 * k).encode())
            for k in range(count)]


def bag_times_ns(bag, topic):
    with Reader(bag) as reader:
        return [t for c, t, _ in reader.messages() if c.topic == topic]


def test_bag_reads_back(tmp_path, recorded_log):
    log_path, model = recorded_log
    bag = str(tmp_path / "bag")
    out = run_module(log_path, bag, "--setup", bc.calib_file("paper_config_I.yaml"))
    assert out.returncode == 0, out.stderr
    assert "/ballchain/s0/field" in out.stdout
    assert "1  (undecodable events)" in out.stdout  # the truncated one: counted, not a traceback

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    with Reader(bag) as reader:
        topics = {c.topic: c for c in reader.connections}
        assert topics["/ballchain/s0/field"].msgtype == "sensor_msgs/msg/MagneticField"
        assert topics["/ballchain/balls"].msgtype == "geometry_msgs/msg/PoseArray"
        assert topics["/ballchain/tip"].msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped"
        assert topics["/ballchain/truth/tip"].msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped"
        assert topics["/diagnostics"].msgtype == "diagnostic_msgs/msg/DiagnosticArray"
        assert topics["/ballchain/params"].msgtype == topics["/ballchain/truth/params"].msgtype == \
            "std_msgs/msg/Float64MultiArray"
        counts = {t: c.msgcount for t, c in topics.items()}
        assert counts["/ballchain/s0/field"] == 100 and counts["/ballchain/s2/field"] == 99  # the missing one
        assert counts["/ballchain/tip"] == counts["/ballchain/balls"] == counts["/ballchain/params"] == 100

        seen = {}
        for connection, timestamp, raw in reader.messages():
            msg = typestore.deserialize_cdr(raw, connection.msgtype)
            seen.setdefault(connection.topic, []).append((timestamp, msg))

    k = 42
    gamma = bc.gamma_from_phi_psi(0.5, 0.01 * k)
    stamp_ns, field = seen["/ballchain/s1/field"][k]
    assert stamp_ns == (T0_US + 2000 * k + 50) * 1000  # the log's receive time
    assert field.header.stamp.sec * 10**9 + field.header.stamp.nanosec == (T0_US + 2000 * k - 100) * 1000
    assert field.header.frame_id == "ballchain_s1"
    np.testing.assert_allclose([field.magnetic_field.x, field.magnetic_field.y, field.magnetic_field.z],
                               model.field(gamma)[3:6])
    np.testing.assert_allclose(np.diag(field.magnetic_field_covariance.reshape(3, 3)),
                               np.square(bc.load_setup(bc.calib_file("paper_config_I.yaml")).sensors[1]["noise_T"]))
    _, balls = seen["/ballchain/balls"][k]
    np.testing.assert_allclose([[p.position.x, p.position.y, p.position.z] for p in balls.poses], model.balls(gamma))
    _, tip = seen["/ballchain/tip"][k]
    np.testing.assert_allclose([tip.pose.pose.position.x, tip.pose.pose.position.y, tip.pose.pose.position.z],
                               model.tip(gamma))
    cov = tip.pose.covariance.reshape(6, 6)
    np.testing.assert_allclose(cov[:3, :3], np.diag([1.0, 2.0, 3.0]) * 1e-8)
    _, params = seen["/ballchain/params"][k]
    assert [d.label for d in params.layout.dim] == ["value,std", "constant_curvature"]
    assert [d.size for d in params.layout.dim] == [2, 2]
    np.testing.assert_allclose(params.data, list(gamma) + [1e-3, -1.0])
    _, diag = seen["/diagnostics"][0]
    values = {kv.key: kv.value for kv in diag.status[0].values}
    assert values["frames_ok"] == "100" and diag.status[0].hardware_id == "/dev/pts/3"


def test_errors(tmp_path, recorded_log):
    log_path, _ = recorded_log
    not_a_log = tmp_path / "notes.txt"
    not_a_log.write_text("hello\n")
    out = run_module(str(not_a_log), str(tmp_path / "bag1"))
    assert out.returncode == 1 and "ballchain.rosbag2:" in out.stderr and out.stderr.count("\n") == 1
    out = run_module(log_path, str(tmp_path / "bag2"), "--prefix", "OTHER_")
    assert out.returncode == 1 and "holds no OTHER_RAW" in out.stderr
    assert not os.path.exists(tmp_path / "bag2")
    os.mkdir(tmp_path / "exists")
    out = run_module(log_path, str(tmp_path / "exists"))
    assert out.returncode == 2 and "must be new" in out.stderr


def test_events_whose_times_do_not_fit_a_bag_are_skipped_and_counted(tmp_path, setup_I):
    # A bag's times are signed 64-bit nanoseconds: 2^62 us overflows them, a negative time is before any.
    good = shape_events(bc.FieldModel(setup_I), 4)
    _, channel, data = good[0]
    log_path = write_log(tmp_path / "run.lcmlog", good[:2] + [(2**62, channel, data), (-1, channel, data)] + good[2:])
    bag = str(tmp_path / "bag")
    out = run_module(log_path, bag)
    assert out.returncode == 0, out.stderr
    assert "2  (events with times out of a bag's range)" in out.stdout
    assert bag_times_ns(bag, "/ballchain/tip") == [utime * 1000 for utime, _, _ in good]


@pytest.mark.parametrize("bytes_left", [5, 60], ids=["in its header", "in its data"])
def test_a_truncated_last_event_is_counted(tmp_path, setup_I, bytes_left):
    events = shape_events(bc.FieldModel(setup_I), 3)
    log_path = write_log(tmp_path / "run.lcmlog", events)
    _, channel, data = events[-1]
    last_event_bytes = 28 + len(channel) + len(data)  # LCM's event header is 28 bytes
    os.truncate(log_path, os.path.getsize(log_path) - last_event_bytes + bytes_left)
    bag = str(tmp_path / "bag")
    out = run_module(log_path, bag)
    assert out.returncode == 0, out.stderr
    assert "1  (truncated last event)" in out.stdout
    assert bag_times_ns(bag, "/ballchain/tip") == [utime * 1000 for utime, _, _ in events[:-1]]
