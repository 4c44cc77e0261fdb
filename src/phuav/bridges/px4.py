"""PX4: an airframe for a phuav vehicle, frame conversions, and PX4's setpoint units.

The conventions are PX4's own, read from its source (control_allocator:
``ActuatorEffectivenessRotors::computeEffectivenessMatrix`` and
``ControlAllocationPseudoInverse``), documented in docs/model.md §9:

* **Frames.**  phuav's body frame Ψ_B is FLU (x forward, to the end-effector;
  y left; z up, along the thrust of level hover) and its inertial frame Ψ_I has
  z up; phuav takes it as ENU (x east, y north, z up), ROS's REP 103 frame.
  PX4's body frame is FRD and its local frame NED.  FLU → FRD is a rotation by
  π about x, ``diag(1, −1, −1)``; ENU → NED swaps x and y and flips z.
* **Rotors.**  PX4 numbers rotors from 0 (phuav's rotor k is PX4's k − 1) and
  describes rotor i by its position ``CA_ROTORi_P{X,Y,Z}`` (m, FRD), its thrust
  axis ``CA_ROTORi_A{X,Y,Z}`` (FRD, normalised by PX4), ``CA_ROTORi_CT`` (N:
  thrust = CT u² for the motor output u ∈ [0, 1]) and ``CA_ROTORi_KM`` (m:
  the propeller's reaction torque is −KM · thrust about the axis; positive KM
  for a rotor spinning counter-clockwise seen from above).  PX4's column of
  the effectiveness matrix for a command u (thrust CT u) is
  ``CT [p × a − KM a ; a]``, rows (τ, f) in FRD.  phuav's column per newton of
  thrust is ``[ξ × u + γ σ u ; u]`` (12) in FLU, so KM = −γ σ: phuav's σ = +1
  (reaction torque along +u, up) is a rotor spinning clockwise seen from
  above, negative KM.
* **Setpoints.**  PX4's allocator takes *normalised* torque and thrust
  setpoints (``VehicleTorqueSetpoint.xyz``, ``VehicleThrustSetpoint.xyz``,
  FRD, in [−1, 1]).  With ``mix = pinv(E)`` it scales the columns of ``mix``
  by ``s`` (:func:`setpoint_scale`: roll and pitch by their column's norm over
  half its non-zero entries, yaw by its largest entry, each thrust axis by the
  mean of its non-zero entries); so the normalised setpoint of a physical wrench W
  (FRD, N m and N) is ``s ⊙ W`` and the motor command is ``pinv(E) W``.
  ``ActuatorMotors.control[i]`` is that command, thrust / CT.

Nothing here talks to PX4: these are the numbers a user's offboard node needs
(README, "PX4").
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "R_FRD_FLU",
    "R_NED_ENU",
    "airframe_params",
    "airframe_text",
    "effectiveness_frd",
    "setpoint_scale",
    "pose_to_ned_frd",
    "twist_to_frd",
    "wrench_to_frd",
    "wrench_to_px4_setpoints",
    "thrusts_to_actuator_motors",
]

#: FLU → FRD (body): a rotation by π about x; its own inverse.
R_FRD_FLU = np.diag([1.0, -1.0, -1.0])
#: ENU → NED (world): x ↔ y, z flipped; its own inverse.
R_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def airframe_params(vehicle) -> dict:
    """PX4's control-allocation parameters of a phuav :class:`~phuav.Multirotor`.

    ``CA_AIRFRAME`` 0 (multicopter), ``CA_ROTOR_COUNT`` and, per rotor i = 0 …
    n − 1 (phuav's rotor i + 1): ``PX, PY, PZ`` (FRD, m), ``AX, AY, AZ`` (FRD,
    unit), ``CT`` (N, the rotor's largest thrust) and ``KM`` (m, −γσ); and
    ``THR_MDL_FAC`` 1, PX4's quadratic thrust model, which CT assumes.
    """
    p = {"CA_AIRFRAME": 0, "CA_ROTOR_COUNT": vehicle.n_rotors}
    for i, r in enumerate(vehicle.rotors):
        pos = R_FRD_FLU @ np.asarray(r.position, dtype=np.float64)
        ax = R_FRD_FLU @ np.asarray(r.axis, dtype=np.float64)
        for name, v in zip(("PX", "PY", "PZ", "AX", "AY", "AZ"), (*pos, *ax)):
            p[f"CA_ROTOR{i}_{name}"] = float(v)
        p[f"CA_ROTOR{i}_CT"] = float(r.thrust_max)
        p[f"CA_ROTOR{i}_KM"] = float(-r.drag_ratio * r.spin)
    p["THR_MDL_FAC"] = 1.0
    return p


def airframe_text(vehicle, name: str = "phuav") -> str:
    """A PX4 airframe file (``param set-default NAME VALUE`` lines) for ``vehicle``."""
    head = [
        "#!/bin/sh",
        "#",
        f"# @name {name} ({vehicle.name}, {vehicle.n_rotors} rotors, written by phuav)",
        "#",
        "# @type Multicopter (fully actuated, fixed-tilt rotors)",
        "# @class Copter",
        "#",
        "# Control allocation from phuav.px4.airframe_params: positions and axes in",
        "# PX4's FRD body frame (phuav's FLU with y and z flipped), rotors numbered",
        "# from 0 (phuav's rotor k is PX4's k - 1), CT the rotor's largest thrust (N),",
        "# KM = -drag_ratio * spin (m; positive for counter-clockwise rotors).",
        "#",
        "",
        ". ${R}etc/init.d/rc.mc_defaults",
        "",
    ]
    body = [f"param set-default {k} {_px4_value(v)}" for k, v in airframe_params(vehicle).items()]
    return "\n".join(head + body) + "\n"


def _px4_value(v) -> str:
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v):.9g}" if abs(v) >= 1e-12 else "0"  # 9 digits: a float32 exactly


def effectiveness_frd(params: dict) -> np.ndarray:
    """PX4's effectiveness matrix E (6, n) from its parameters, rows (τ, f) in FRD,
    columns per unit motor command (``computeEffectivenessMatrix``)."""
    n = int(params["CA_ROTOR_COUNT"])
    E = np.zeros((6, n))
    for i in range(n):
        p = np.array([params[f"CA_ROTOR{i}_P{c}"] for c in "XYZ"], dtype=np.float64)
        a = np.array([params[f"CA_ROTOR{i}_A{c}"] for c in "XYZ"], dtype=np.float64)
        a = a / np.linalg.norm(a)
        ct, km = params[f"CA_ROTOR{i}_CT"], params[f"CA_ROTOR{i}_KM"]
        E[:3, i] = ct * np.cross(p, a) - ct * km * a
        E[3:, i] = ct * a
    return E


def setpoint_scale(E: np.ndarray) -> np.ndarray:
    """PX4's normalisation ``s`` (6,) of the allocation (current PX4's
    ``ControlAllocationPseudoInverse::updateControlAllocationMatrixScale``, roll,
    pitch and yaw normalised): the normalised setpoint is ``s ⊙ W``.

    Roll and pitch: ``sqrt(‖mix_j‖² / (m_j / 2))`` with ``m_j`` the rotors whose
    entry of column j exceeds 1e-3, the larger of the two for both; yaw: the
    largest entry of its column; each thrust axis: the mean of its non-zero
    entries' magnitudes (an axis no rotor acts on takes z's).  Older PX4
    releases divided by n/2 and used one thrust scale for the three axes."""
    mix = np.linalg.pinv(E)
    s = np.ones(6)
    rp = []
    for j in (0, 1):
        m = int(np.sum(np.abs(mix[:, j]) > 1e-3))
        rp.append(np.sqrt(mix[:, j] @ mix[:, j] / (m / 2.0)) if m else 1.0)
    s[0] = s[1] = max(rp)
    s[2] = mix[:, 2].max()
    eps = np.finfo(np.float32).eps
    for j in (5, 4, 3):  # z first: x and y fall back on it
        a = np.abs(mix[:, j])
        nz = int(np.sum(a > eps))
        s[j] = a.sum() / nz if nz else s[5]
    return s


def pose_to_ned_frd(H) -> tuple[np.ndarray, np.ndarray]:
    """phuav's pose H^I_B (ENU world, FLU body; (..., 4, 4)) as PX4's position
    (NED, m) and attitude quaternion (w, x, y, z) of FRD in NED."""
    from scipy.spatial.transform import Rotation

    H = np.asarray(H, dtype=np.float64)
    p = H[..., :3, 3] @ R_NED_ENU.T
    R = R_NED_ENU @ H[..., :3, :3] @ R_FRD_FLU.T
    q = Rotation.from_matrix(R).as_quat()  # (x, y, z, w)
    q = np.concatenate([q[..., 3:], q[..., :3]], axis=-1)
    return p, np.where(q[..., :1] < 0.0, -q, q)  # w ≥ 0, as PX4 keeps it


def twist_to_frd(T) -> np.ndarray:
    """A body twist (ω, v) (..., 6) from FLU to FRD (PX4's body rates and velocity)."""
    T = np.asarray(T, dtype=np.float64)
    return np.concatenate([T[..., :3] @ R_FRD_FLU.T, T[..., 3:] @ R_FRD_FLU.T], axis=-1)


def wrench_to_frd(W) -> np.ndarray:
    """A body wrench (τ, f) (..., 6) from FLU to FRD; FRD to FLU is the same map."""
    return twist_to_frd(W)


def wrench_to_px4_setpoints(W, vehicle) -> tuple[np.ndarray, np.ndarray]:
    """A desired body wrench (τ, f) in phuav's FLU (N m, N), such as the
    EB-PBC's, as PX4's normalised ``VehicleTorqueSetpoint.xyz`` and
    ``VehicleThrustSetpoint.xyz`` (FRD) for the airframe of
    :func:`airframe_params`.  Values beyond [−1, 1] are beyond what PX4 allocates."""
    s = setpoint_scale(effectiveness_frd(airframe_params(vehicle)))
    sp = s * wrench_to_frd(W)
    return sp[..., :3], sp[..., 3:]


def thrusts_to_actuator_motors(lam, vehicle) -> np.ndarray:
    """Rotor thrusts λ (N, phuav's order) as ``ActuatorMotors.control`` (PX4's
    order, the same rotors from 0): thrust / CT with THR_MDL_FAC = 1."""
    ct = np.array([r.thrust_max for r in vehicle.rotors])
    return np.asarray(lam, dtype=np.float64) / ct
