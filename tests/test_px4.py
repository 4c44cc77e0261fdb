"""PX4 ([6/6] item 2): the airframe's parameters against numbers written from the
geometry, PX4's effectiveness formula (from its ActuatorEffectivenessRotors)
against phuav's allocation matrix, PX4's setpoint normalisation, and the frames.

Tolerances: double round-off of a few operations on O(1) numbers (a few ulp,
bounds ≈ 10× observed; pinv's SVD likewise); the 9 significant digits the airframe
file prints (%.9g: ≤ 5e-9 relative per parameter), bound 8× the error observed for
the three vehicles tested; exact equality where the map only permutes and flips
signs; the setpoints' range [−1, 1] is PX4's specification, not an accuracy.  Note
pytest.approx(x, rel=r) alone keeps its default abs=1e-12, so abs=0 is given."""

from __future__ import annotations

import math

import numpy as np
import pytest

from phuav.bridges.px4 import (
    airframe_params,
    pose_to_ned_frd,
    setpoint_scale,
    thrusts_to_actuator_motors,
    twist_to_frd,
    wrench_to_px4_setpoints,
)
from phuav.model.vehicle import Hexarotor
from test_cli import cli

S47, C47 = math.sin(math.radians(47.0)), math.cos(math.radians(47.0))


def _parse(text: str) -> dict:
    out = {}
    for line in text.splitlines():
        if line.startswith("param set-default "):
            _, _, name, value = line.split()
            out[name] = float(value)
    return out


def _px4_effectiveness(p: dict) -> np.ndarray:
    """PX4's computeEffectivenessMatrix, written out here from its C++ source:
    thrust = ct · a, moment = ct · p × a − ct · km · a, a normalised; rows (τ, f)."""
    n = int(p["CA_ROTOR_COUNT"])
    E = np.zeros((6, n))
    for i in range(n):
        pos = np.array([p[f"CA_ROTOR{i}_PX"], p[f"CA_ROTOR{i}_PY"], p[f"CA_ROTOR{i}_PZ"]])
        a = np.array([p[f"CA_ROTOR{i}_AX"], p[f"CA_ROTOR{i}_AY"], p[f"CA_ROTOR{i}_AZ"]])
        a /= np.linalg.norm(a)
        ct, km = p[f"CA_ROTOR{i}_CT"], p[f"CA_ROTOR{i}_KM"]
        E[:3, i] = ct * np.cross(pos, a) - ct * km * a
        E[3:, i] = ct * a
    return E


def test_betax_airframe_numbers_from_the_geometry():
    """Rotor 1 (PX4's 0) on body +x, canted +47° about x; rotor 2 (PX4's 1) at
    60°, canted −47°; FLU → FRD flips y and z; σ_k = (−1)^k, KM = −γσ
    (README Conventions); CT = k_f ω_max² = 2.031e-5 · 920²."""
    p = airframe_params(Hexarotor.betax())
    assert p["CA_AIRFRAME"] == 0 and p["CA_ROTOR_COUNT"] == 6
    r0 = [p[f"CA_ROTOR0_{c}"] for c in ("PX", "PY", "PZ", "AX", "AY", "AZ", "KM")]
    # u1 = Rx(47°) e3 = (0, −sin 47°, cos 47°) in FLU -> (0, sin 47°, −cos 47°) in FRD
    # (sin, cos and a rotation of O(1) numbers: observed 1.1e-16 here and below)
    assert r0 == pytest.approx([0.34, 0.0, 0.0, 0.0, S47, -C47, +0.0135], abs=1e-15)
    r1 = [p[f"CA_ROTOR1_{c}"] for c in ("PX", "PY", "PZ", "AX", "AY", "AZ", "KM")]
    # ξ2 = 0.34 (cos 60°, sin 60°, 0); u2 = Rz(60°) (0, sin 47°, cos 47°)
    s60, c60 = math.sin(math.pi / 3), 0.5
    assert r1 == pytest.approx(
        [0.34 * c60, -0.34 * s60, 0.0, -s60 * S47, -c60 * S47, -C47, -0.0135], abs=1e-15
    )
    # 17.19 N, the same product k_f ω_max² (observed bit-equal): a few ulp
    assert p["CA_ROTOR0_CT"] == pytest.approx(2.031e-5 * 920.0**2, rel=1e-15, abs=0)
    assert p["THR_MDL_FAC"] == 1.0


@pytest.mark.parametrize(
    "overrides",
    [{}, {"alpha_deg": 30.0}, {"com_offset": (0.02, -0.01, 0.03), "L": 0.3, "drag_ratio": 0.02}],
)
def test_px4_effectiveness_equals_phuav_allocation(overrides):
    """E from the printed airframe by PX4's formula, back to FLU (y and z of both
    blocks flipped), per newton (÷ CT), is phuav's M of (12), to the 9 digits printed."""
    v = Hexarotor.betax(**overrides)
    args = ["px4", "airframe"]
    for k, x in overrides.items():
        args += ["--set", f"vehicle.{k}={list(x) if isinstance(x, tuple) else x}"]
    r = cli(*args)
    assert r.returncode == 0, r.stderr
    p = _parse(r.stdout)
    E = _px4_effectiveness(p)
    F = np.diag([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])
    ct = np.array([p[f"CA_ROTOR{i}_CT"] for i in range(6)])
    # %.9g rounds each printed position and axis by ≤ 5e-9 relative (CT cancels in
    # E / CT); entries of M are ≤ 1: observed 2.5e-10 at most over the three vehicles
    np.testing.assert_allclose(F @ E / ct, v.allocation_matrix, rtol=0, atol=2e-9)


def test_setpoint_scale_of_an_upright_quad_is_the_share_of_full_thrust():
    """PX4's meaning of a normalised thrust setpoint, by hand: an upright quad X
    (axes −z in FRD, arms at (±d, ±d)) with CT = 6.5 N has pinv rows −1/(4 CT)
    for thrust, so the scale is 1/(4 CT): hovering with 4 λ = m g gives −λ/CT,
    each motor's share of its full thrust.  Roll: pinv entries ±1/(4 CT d), so
    sqrt(4 (1/(4 CT d))² / (n/2)); yaw: ±1/(4 CT KM), the largest taken."""
    ct, km, d = 6.5, 0.05, 0.15
    pos = [(d, d), (-d, -d), (d, -d), (-d, d)]
    spin = [1, 1, -1, -1]
    E = np.zeros((6, 4))
    for i, ((x, y), s) in enumerate(zip(pos, spin)):
        a = np.array([0.0, 0.0, -1.0])
        E[:3, i] = ct * np.cross([x, y, 0.0], a) - ct * km * s * a
        E[3:, i] = ct * a
    sc = setpoint_scale(E)
    # pinv by SVD of a 6×4 matrix, then row norms: observed ≤ 3.6e-16 relative
    rel = 5e-15
    assert sc[3] == pytest.approx(1.0 / (4.0 * ct), rel=rel, abs=0)  # only z has thrust
    # roll: τ_x = ct · y · (−a_z)… each rotor ±ct d: pinv column entries ±1/(4 ct d)
    assert sc[0] == pytest.approx(math.sqrt(4 * (1 / (4 * ct * d)) ** 2 / 2.0), rel=rel, abs=0)
    assert sc[2] == pytest.approx(1.0 / (4.0 * ct * km), rel=rel, abs=0)
    lam = 3.0
    W = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -4 * lam])  # FRD: up is −z
    assert (sc * W)[5] == pytest.approx(-lam / ct, rel=rel, abs=0)


def test_setpoint_scale_counts_only_the_rotors_that_act_on_roll():
    """A "+" quad (arms on the body axes, upright): rotors 1, 2 on x do not act on
    roll, so PX4 counts m = 2 roll entries, ±1/(2 CT d) each: s_roll =
    sqrt((2/(2 CT d)²) / (2/2)) = 1/(√2 CT d) (older PX4, n/2: 1/(2 CT d))."""
    ct, km, d = 6.5, 0.05, 0.2
    E = np.zeros((6, 4))
    for i, ((x, y), sg) in enumerate(zip([(d, 0), (-d, 0), (0, d), (0, -d)], [1, 1, -1, -1])):
        a = np.array([0.0, 0.0, -1.0])
        E[:3, i] = ct * np.cross([x, y, 0.0], a) - ct * km * sg * a
        E[3:, i] = ct * a
    sc = setpoint_scale(E)
    # pinv by SVD, as above: observed ≤ 5.4e-16 relative
    assert sc[0] == pytest.approx(1.0 / (math.sqrt(2.0) * ct * d), rel=5e-15, abs=0)
    assert sc[3] == sc[4] == sc[5] == pytest.approx(1.0 / (4.0 * ct), rel=5e-15, abs=0)


def test_setpoints_allocated_by_px4_give_phuavs_thrusts():
    """The normalised setpoints of a wrench, through PX4's normalised mix
    (pinv(E) with its columns ÷ s), give the motor commands λ/CT of phuav's M⁺W."""
    v = Hexarotor.betax()
    lam = np.array([4.0, 3.0, 5.5, 4.2, 2.0, 6.0])
    W = v.allocation_matrix @ lam  # FLU
    tau_sp, thr_sp = wrench_to_px4_setpoints(W, v)
    p = airframe_params(v)
    E = _px4_effectiveness(p)
    mix_n = np.linalg.pinv(E) / setpoint_scale(E)
    u = mix_n @ np.concatenate([tau_sp, thr_sp])
    # two pinv (SVD) products of a 6×6 matrix on commands u ≤ 0.35: observed 3.1e-16
    np.testing.assert_allclose(u, thrusts_to_actuator_motors(lam, v), rtol=0, atol=3e-15)
    assert np.all(np.abs(np.concatenate([tau_sp, thr_sp])) <= 1.0)  # PX4's range (a spec)


def test_frames_by_hand():
    """phuav's identity pose: body x = ENU east; in NED/FRD that is yaw +90°,
    q = (cos 45°, 0, 0, sin 45°); a position (1, 2, 3) ENU is (2, 1, −3) NED."""
    H = np.eye(4)
    H[:3, 3] = [1.0, 2.0, 3.0]
    p, q = pose_to_ned_frd(H)
    # a permutation and sign flips of small integers: exact
    np.testing.assert_array_equal(p, [2.0, 1.0, -3.0])
    # a rotation matrix to a quaternion (a square root): observed 1.1e-16
    q_exp = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]
    np.testing.assert_allclose(q, q_exp, rtol=0, atol=1e-15)
    # a roll rate about FLU x stays about FRD x; a left velocity is −y; up is −z (exact)
    np.testing.assert_array_equal(twist_to_frd([1, 2, 3, 4, 5, 6]), [1, -2, -3, 4, -5, -6])


def test_the_cli_airframe_is_a_px4_file():
    r = cli("px4", "airframe", "--name", "betax_test")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == "#!/bin/sh" and "# @name betax_test" in lines[2]
    assert ". ${R}etc/init.d/rc.mc_defaults" in lines
    assert sum(line.startswith("param set-default CA_ROTOR") for line in lines) == 1 + 6 * 8
    bad = cli("px4", "airframe", "--set", "vehicle.alpha_deg=-5")
    assert bad.returncode == 2 and "alpha_deg" in bad.stderr and "Traceback" not in bad.stderr
