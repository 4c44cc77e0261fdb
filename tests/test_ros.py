"""ROS 2 bags ([6/6] item 1): a run written as a rosbag2 in MCAP storage, read
back with the independent ``mcap`` / ``mcap-ros2-support`` readers (and rosbags'
own), against log.csv.

Tolerances: the bag carries the logged floats exactly (exact equality); the
quantities it derives (the quaternion, the body-frame velocity, the rotor
speed) are compared with the same formulas written out here, to double
round-off, a few ulps."""

from __future__ import annotations

import builtins
import math

import numpy as np
import pandas as pd
import pytest

from test_cli import cli

TOPICS = {
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/pose": "geometry_msgs/msg/PoseStamped",
    "/setpoint": "geometry_msgs/msg/PoseStamped",
    "/twist": "geometry_msgs/msg/TwistStamped",
    "/wrench/desired": "geometry_msgs/msg/WrenchStamped",
    "/wrench/actual": "geometry_msgs/msg/WrenchStamped",
    "/wrench/sensor": "geometry_msgs/msg/WrenchStamped",
    "/wrench/estimated": "geometry_msgs/msg/WrenchStamped",
    "/rotors": "sensor_msgs/msg/JointState",
    "/pwm": "std_msgs/msg/Float64MultiArray",
    "/force/normal": "std_msgs/msg/Float64",
    "/force/measured": "std_msgs/msg/Float64",
    "/energy/energy": "std_msgs/msg/Float64",
    "/energy/balance": "std_msgs/msg/Float64",
}


def _zyx(roll, pitch, yaw):
    """R = Rz(yaw) Ry(pitch) Rx(roll), degrees, written out (README Conventions)."""
    r, p, y = map(math.radians, (roll, pitch, yaw))
    Rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    Ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    Rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _quat_matrix(q):
    """The rotation of a unit quaternion (x, y, z, w), written out."""
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("ros")
    r = cli("run", "wall-push", "--duration", "35", "--no-plots", "--mcap", "--out", "w", cwd=d)
    assert r.returncode == 0, r.stderr
    assert "bag/" in r.stdout.strip().splitlines()[-1]
    return d / "w"


def test_the_bag_reads_back_with_the_mcap_readers(run):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    log = pd.read_csv(run / "log.csv")
    files = list((run / "bag").glob("*.mcap"))
    assert len(files) == 1
    with open(files[0], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        counts = summary.statistics.channel_message_counts
        seen = {ch.topic: (summary.schemas[ch.schema_id].name, counts[cid])
                for cid, ch in summary.channels.items()}  # fmt: skip
        for topic, msgtype in TOPICS.items():
            n = 1 if topic == "/tf_static" else len(log)
            assert seen[topic] == (msgtype, n), topic
        assert sum(t.startswith("/energy/") for t in seen) >= 12
        picks = {0, 700, 1500, len(log) - 1}  # t = 0, 7, 15 s (before contact), 35 s (pressing)
        msgs = {}
        for _, ch, msg, dec in reader.iter_decoded_messages(
            topics=["/pose", "/twist", "/rotors", "/tf", "/force/normal"]
        ):
            i = round((dec.header.stamp.sec + dec.header.stamp.nanosec * 1e-9) * 100) if hasattr(
                dec, "header") else round(msg.log_time * 1e-7)  # fmt: skip
            if ch.topic == "/tf":
                i = round(dec.transforms[0].header.stamp.sec * 100
                          + dec.transforms[0].header.stamp.nanosec * 1e-7)  # fmt: skip
            if i in picks:
                msgs[(ch.topic, i)] = (dec, msg.log_time)
    k_f = 2.031e-5
    for i in picks:
        row = log.iloc[i]
        pose, t_ns = msgs[("/pose", i)]
        assert t_ns == round(row["t"] * 1e9)  # bag time = simulation time
        assert pose.header.frame_id == "world"
        p = pose.pose.position
        assert (p.x, p.y, p.z) == (row["x"], row["y"], row["z"])  # exactly the logged floats
        R = _zyx(row["roll"], row["pitch"], row["yaw"])
        # R → quaternion against R from the logged degrees: round-off, observed 1.1e-16
        np.testing.assert_allclose(_quat_matrix(pose.pose.orientation), R, rtol=0, atol=1e-15)
        tw, _ = msgs[("/twist", i)]
        assert tw.header.frame_id == "base_link"
        v = R.T @ row[["vx", "vy", "vz"]].to_numpy(dtype=float)  # world -> body
        # round-off of Rᵀ v at |v| ≤ 0.03 m/s here: observed 6.9e-18 m/s
        np.testing.assert_allclose([tw.twist.linear.x, tw.twist.linear.y, tw.twist.linear.z], v,
                                   rtol=0, atol=5e-17)  # fmt: skip
        assert tw.twist.angular.x == row["wx"]
        js, _ = msgs[("/rotors", i)]
        lam = row[[f"lambda_{k}" for k in range(1, 7)]].to_numpy(dtype=float)
        assert js.name == [f"rotor_{k}" for k in range(1, 7)]
        np.testing.assert_array_equal(js.effort, lam)
        # √(λ/k_f) in another evaluation order differs by ≤ 2 ulp; observed identical
        np.testing.assert_allclose(js.velocity, np.sqrt(lam / k_f), rtol=1e-15)
        tf, _ = msgs[("/tf", i)]
        frames = [(x.header.frame_id, x.child_frame_id) for x in tf.transforms]
        assert frames == [("world", "base_link"), ("base_link", "tool"), ("world", "setpoint")]
        assert tf.transforms[1].transform.translation.x == 0.5  # the tip, 0.5 m ahead (betaX)
        fn, _ = msgs[("/force/normal", i)]
        assert fn.data == row["force_normal"]
    assert msgs[("/force/normal", len(log) - 1)][0].data > 0.0  # the last pick is in contact


def test_rosbags_reads_it_too(run):
    from rosbags.rosbag2 import Reader

    with Reader(run / "bag") as r:
        n = {c.topic: c.msgcount for c in r.connections}
    assert n["/pose"] == len(pd.read_csv(run / "log.csv"))


def test_export_of_a_run_folder(run, tmp_path):
    r = cli("export", str(run), "--out", str(tmp_path / "b"), "--every", "10")
    assert r.returncode == 0, r.stderr and "Foxglove" in r.stdout
    from rosbags.rosbag2 import Reader

    with Reader(tmp_path / "b") as rd:
        n = {c.topic: c.msgcount for c in rd.connections}
    assert n["/pose"] == 351  # 3501 samples, every 10th
    again = cli("export", str(run), "--out", str(tmp_path / "b"))
    assert again.returncode == 2 and "exists" in again.stderr
    empty = cli("export", str(tmp_path))
    assert empty.returncode == 2 and "no log.csv and metadata.json" in empty.stderr
    import shutil

    mixed = tmp_path / "mixed"
    shutil.copytree(run, mixed, ignore=shutil.ignore_patterns("bag"))
    with open(mixed / "log.csv", "a") as f:
        f.write("1,2,3\n")  # a log that is not the one its metadata.json was written with
    bad = cli("export", str(mixed), "--out", str(tmp_path / "c"))
    assert bad.returncode == 2 and "does not belong to this metadata.json" in bad.stderr


def test_without_the_ros_extra_one_line_names_it(monkeypatch, tmp_path):
    from phuav.bridges import ros

    real = builtins.__import__

    def no_rosbags(name, *a, **k):
        if name.startswith("rosbags"):
            raise ModuleNotFoundError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_rosbags)
    with pytest.raises(ModuleNotFoundError, match=r'pip install "phuav\[ros\]"'):
        ros.write_mcap(pd.DataFrame({"t": [0.0]}), {}, tmp_path / "b")
