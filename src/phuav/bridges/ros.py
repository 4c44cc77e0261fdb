"""ROS 2 bags: a run as a rosbag2 in MCAP storage, for Foxglove and PlotJuggler.

Written with ``rosbags`` (pure Python, no ROS install: the ``ros`` extra), in
standard message types, one message per logged sample and topic, header
stamps and bag times the simulation time:

=====================  ===============================  =====================================
topic                  type                             what
=====================  ===============================  =====================================
``/tf``                tf2_msgs/TFMessage               world → base_link (the body at its CoM),
                                                        base_link → tool (the end-effector tip),
                                                        world → setpoint (the set-point of Ψ_CS)
``/tf_static``         tf2_msgs/TFMessage               world → wall (the wall's point, world
                                                        axes), once, when the run has a wall
``/pose``              geometry_msgs/PoseStamped        the body frame at the CoM, in world
``/setpoint``          geometry_msgs/PoseStamped        the set-point of Ψ_CS, in world
``/twist``             geometry_msgs/TwistStamped       body twist in base_link (ω; v of the CoM)
``/wrench/desired``    geometry_msgs/WrenchStamped      the controller's wrench, base_link, CoM
``/wrench/actual``     geometry_msgs/WrenchStamped      the rotors' wrench, base_link, CoM
``/wrench/sensor``     geometry_msgs/WrenchStamped      the wall sensor: the tip's wrench on the
                                                        wall, at the wall's point, frame ``wall``
``/wrench/estimated``  geometry_msgs/WrenchStamped      the wrench observer's estimate of the
                                                        environment's wrench on the vehicle,
                                                        base_link, CoM (runs with an observer)
``/rotors``            sensor_msgs/JointState           rotor_1 … rotor_n: velocity = ω (rad/s),
                                                        effort = thrust λ (N), after the motor lag
``/pwm``               std_msgs/Float64MultiArray       PWM % of rotors 1 … n (one dimension,
                                                        label ``rotor``, size n, stride n)
``/force/normal``,     std_msgs/Float64                 the true and the sensed normal contact
``/force/measured``                                     force (N)
``/energy/NAME``       std_msgs/Float64                 one topic per energy column of log.csv
                                                        (``energy`` is H_cl; J)
=====================  ===============================  =====================================

Frames follow REP 103/105 without a conversion: phuav's inertial frame Ψ_I
has z up (here ``world``, x east, y north as ENU) and its body frame Ψ_B is
x forward (to the tool), y left, z up (``base_link``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["write_mcap", "ENERGY_TOPICS"]

#: The energy columns of log.csv published as ``/energy/NAME`` (those present).
ENERGY_TOPICS = (
    "energy", "H_p", "E_kin", "V_wall", "E_damp", "E_mismatch", "E_saturation", "E_contact",
    "E_wind", "E_ext", "E_ref", "balance", "balance_phys",
)  # fmt: skip


def _require_rosbags():
    try:
        import rosbags  # noqa: F401
    except ModuleNotFoundError:
        raise ModuleNotFoundError(
            'writing a ROS 2 bag needs the ros extra: pip install "phuav[ros]"'
        ) from None


def _quats(roll, pitch, yaw):
    """(x, y, z, w) of ZYX angles in degrees (phuav's log convention)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], axis=-1), degrees=True)


def write_mcap(df, meta: dict, path, *, every: int = 1) -> Path:
    """Write one vehicle's log (the columns of ``log.csv`` in ``df``, the run's
    ``metadata.json`` as ``meta``) as a rosbag2 folder in MCAP storage at ``path``
    (which must not exist).  ``every``: keep every k-th sample.  Returns ``path``."""
    _require_rosbags()
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    if path.exists():
        raise FileExistsError(f"{path} exists: a rosbag2 is a new folder; remove it or pick --out")
    if not int(every) >= 1:
        raise ValueError(f"every must be an integer >= 1; got {every!r}")
    df = df.iloc[:: int(every)].reset_index(drop=True)
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    n = int(meta.get("n_rotors", 6))
    veh = (meta.get("scenario") or {}).get("vehicle") or {}
    k_f = float(veh.get("k_f") or 2.031e-5)
    com = np.asarray(veh.get("com_offset") or (0.0, 0.0, 0.0), dtype=np.float64)
    tip = np.array([float(veh.get("ee_control_point", 0.5)), 0.0, 0.0]) - com
    wall = ((meta.get("scenario") or {}).get("environment") or {}).get("wall")

    t = df["t"].to_numpy()
    sec = np.floor(t).astype(np.int64)
    nsec = np.round((t - sec) * 1e9).astype(np.int64)
    carry = nsec >= 1_000_000_000
    sec, nsec = sec + carry, np.where(carry, nsec - 1_000_000_000, nsec)
    stamp_ns = sec * 1_000_000_000 + nsec

    rot = _quats(df["roll"].to_numpy(), df["pitch"].to_numpy(), df["yaw"].to_numpy())
    q = rot.as_quat()
    q_d = _quats(*(df[c].to_numpy() for c in ("roll_d", "pitch_d", "yaw_d"))).as_quat()
    p = df[["x", "y", "z"]].to_numpy()
    p_d = df[["x_d", "y_d", "z_d"]].to_numpy()
    v_body = rot.inv().apply(df[["vx", "vy", "vz"]].to_numpy(dtype=np.float64, copy=True))
    w_body = df[["wx", "wy", "wz"]].to_numpy()
    lam = df[[f"lambda_{k}" for k in range(1, n + 1)]].to_numpy()
    omega = np.sqrt(np.maximum(lam, 0.0) / k_f)
    pwm = df[[f"pwm_{k}" for k in range(1, n + 1)]].to_numpy()

    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Vec3, Point, Quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Point"], T[
        "geometry_msgs/msg/Quaternion"]  # fmt: skip
    Pose, PoseSt = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/PoseStamped"]
    Tf, TfSt, TFMsg = T["geometry_msgs/msg/Transform"], T["geometry_msgs/msg/TransformStamped"], T[
        "tf2_msgs/msg/TFMessage"]  # fmt: skip
    Twist, TwistSt = T["geometry_msgs/msg/Twist"], T["geometry_msgs/msg/TwistStamped"]
    Wrench, WrenchSt = T["geometry_msgs/msg/Wrench"], T["geometry_msgs/msg/WrenchStamped"]
    Joint, F64 = T["sensor_msgs/msg/JointState"], T["std_msgs/msg/Float64"]
    F64A, Layout, Dim = T["std_msgs/msg/Float64MultiArray"], T["std_msgs/msg/MultiArrayLayout"], T[
        "std_msgs/msg/MultiArrayDimension"]  # fmt: skip

    def v3(a):
        return Vec3(x=float(a[0]), y=float(a[1]), z=float(a[2]))

    def quat(a):
        return Quat(x=float(a[0]), y=float(a[1]), z=float(a[2]), w=float(a[3]))

    def pose(xyz, xyzw):
        return Pose(position=Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
                    orientation=quat(xyzw))  # fmt: skip

    def tfst(h, parent, child, xyz, xyzw):
        return TfSt(header=Header(stamp=h.stamp, frame_id=parent), child_frame_id=child,
                    transform=Tf(translation=v3(xyz), rotation=quat(xyzw)))  # fmt: skip

    def wrench(row, prefix):
        return Wrench(force=v3(row[prefix + 3 : prefix + 6]), torque=v3(row[prefix : prefix + 3]))

    names = [f"rotor_{k}" for k in range(1, n + 1)]
    energy = [c for c in ENERGY_TOPICS if c in df]
    E = {c: df[c].to_numpy(dtype=np.float64) for c in energy}
    f_n = df["force_normal"].to_numpy(dtype=np.float64) if wall else None
    f_m = df["force_measured"].to_numpy(dtype=np.float64) if wall else None
    W_des = df[[f"W_des_{a}" for a in ("tau_x", "tau_y", "tau_z", "f_x", "f_y", "f_z")]].to_numpy()
    W_act = df[[f"W_act_{a}" for a in ("tau_x", "tau_y", "tau_z", "f_x", "f_y", "f_z")]].to_numpy()
    W_sen = df[[f"sensor_{a}" for a in ("tx", "ty", "tz", "fx", "fy", "fz")]].to_numpy()
    est = "W_est_f_x" in df
    if est:
        W_est = df[[f"W_est_{a}" for a in ("tau_x", "tau_y", "tau_z", "f_x", "f_y", "f_z")]]
        W_est = W_est.to_numpy()
    layout = Layout(dim=[Dim(label="rotor", size=n, stride=n)], data_offset=0)
    e = np.zeros(4)
    e[3] = 1.0  # the identity quaternion (x, y, z, w)

    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        con = {}
        for topic, mt in (
            ("/tf", TFMsg), ("/tf_static", TFMsg), ("/pose", PoseSt), ("/setpoint", PoseSt),
            ("/twist", TwistSt), ("/wrench/desired", WrenchSt), ("/wrench/actual", WrenchSt),
            ("/wrench/sensor", WrenchSt), ("/wrench/estimated", WrenchSt), ("/rotors", Joint),
            ("/pwm", F64A),
            ("/force/normal", F64), ("/force/measured", F64),
            *((f"/energy/{c}", F64) for c in energy),
        ):  # fmt: skip
            if topic == "/tf_static" and not wall:
                continue
            if topic.startswith(("/wrench/sensor", "/force/")) and not wall:
                continue
            if topic == "/wrench/estimated" and not est:
                continue
            con[topic] = w.add_connection(topic, mt.__msgtype__, typestore=ts)

        def put(topic, msg, when):
            w.write(con[topic], int(when), ts.serialize_cdr(msg, msg.__msgtype__))

        if wall:
            h0 = Header(stamp=Time(sec=int(sec[0]), nanosec=int(nsec[0])), frame_id="world")
            put("/tf_static", TFMsg(transforms=[tfst(h0, "world", "wall", wall["point"], e)]),
                stamp_ns[0])  # fmt: skip
        for i in range(len(df)):
            stamp = Time(sec=int(sec[i]), nanosec=int(nsec[i]))
            hw = Header(stamp=stamp, frame_id="world")
            hb = Header(stamp=stamp, frame_id="base_link")
            when = stamp_ns[i]
            put("/tf", TFMsg(transforms=[
                tfst(hw, "world", "base_link", p[i], q[i]),
                tfst(hb, "base_link", "tool", tip, e),
                tfst(hw, "world", "setpoint", p_d[i], q_d[i]),
            ]), when)  # fmt: skip
            put("/pose", PoseSt(header=hw, pose=pose(p[i], q[i])), when)
            put("/setpoint", PoseSt(header=hw, pose=pose(p_d[i], q_d[i])), when)
            put("/twist", TwistSt(header=hb, twist=Twist(linear=v3(v_body[i]),
                                                         angular=v3(w_body[i]))), when)  # fmt: skip
            put("/wrench/desired", WrenchSt(header=hb, wrench=wrench(W_des[i], 0)), when)
            put("/wrench/actual", WrenchSt(header=hb, wrench=wrench(W_act[i], 0)), when)
            if est:
                put("/wrench/estimated", WrenchSt(header=hb, wrench=wrench(W_est[i], 0)), when)
            put("/rotors", Joint(header=hb, name=names, position=np.zeros(0),
                                 velocity=omega[i].copy(), effort=lam[i].copy()), when)  # fmt: skip
            put("/pwm", F64A(layout=layout, data=pwm[i].copy()), when)
            if wall:
                hwall = Header(stamp=stamp, frame_id="wall")
                put("/wrench/sensor", WrenchSt(header=hwall, wrench=wrench(W_sen[i], 0)), when)
                put("/force/normal", F64(data=float(f_n[i])), when)
                put("/force/measured", F64(data=float(f_m[i])), when)
            for c in energy:
                put(f"/energy/{c}", F64(data=float(E[c][i])), when)
    return path
