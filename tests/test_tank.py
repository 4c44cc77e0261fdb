"""The energy tank, variable stiffness and priority allocation (docs/model.md §2.4, §3.8).

Expected values come from outside the code under test: scipy's bounded least
squares for the allocation, the closed form ½ Δk |ξ|² of the spring (33) for
a stiffness step, and the tank's bounds and ledger as docs/model.md states
them.

Tolerances, by class: solver and closed-form comparisons agree to double
round-off (scaled by the problem's condition number) or to the tank's
bisection resolution (2⁻²⁴ of the move); the tank's ledger closes to round-off
summed over the run; energy balances to RKMK4 truncation error at h = 1 ms
(deterministic, seeded runs: bounds 2-10x above the observed residual);
forces, spring energies and contact fractions of the built-in runs sit within
a few times their observed deviation from the numbers README.md quotes; the
bounds g_max, T_min and T_max are specifications, not accuracies.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from phuav.app.schema import build, load_scenario
from phuav.control.tank import TANK_STATE, TankEBPBC
from phuav.model.vehicle import TORQUE_WEIGHT, Hexarotor, allocate

FLOWS = ["tank_damp", "tank_mismatch", "tank_sat", "tank_ref", "tank_spill", "tank_unpaid"]


def _run(name, duration=None, **overrides):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the paper's K_o breaks Assumption 1 (known)
        sc = load_scenario(name, overrides=[f"{k}={v}" for k, v in overrides.items()])
        sim, H0, T0 = build(sc)
        return sim.run(duration or sc.duration, H0=H0, T0=T0), sim


# ------------------------------------------------------------ allocation
@pytest.mark.parametrize("mode", ["priority", "priority-force"])
def test_priority_allocation_is_scipys_bounded_least_squares(mode):
    """λ* = argmin ‖S (M λ − W)‖ over the thrust box, against scipy's lsq_linear
    (an independent solver): both solve it to round-off, ε cond(S M) |λ| with
    cond = 5 (priority) and 43 (priority-force); observed 8.7e-14 N and 1.6e-12 N."""
    v = Hexarotor.betax()
    M, Mp = v.allocation_matrix, v.allocation_pinv
    lo, hi = v.thrust_min, v.thrust_max
    w = TORQUE_WEIGHT if mode == "priority" else 1.0 / TORQUE_WEIGHT
    S = np.diag([w] * 3 + [1.0] * 3)
    rng = np.random.default_rng(7)
    hover = np.array([0, 0, 0, 0, 0, v.mass * 9.81])
    n_sat = 0
    for _ in range(200):
        W = hover + rng.normal(0, [0.6, 0.6, 0.6, 6.0, 6.0, 6.0])
        a = allocate(M, Mp, lo, hi, W, mode=mode)
        ref = lsq_linear(S @ M, S @ W, bounds=(lo, hi), method="bvls", tol=1e-14)
        tol = {"priority": 1e-12, "priority-force": 1e-11}[mode]
        np.testing.assert_allclose(a.thrust, ref.x, rtol=0, atol=tol)
        n_sat += bool(np.any(a.saturated_low | a.saturated_high))
        # the same product twice: round-off of a ~20 N wrench, observed 7.1e-15
        np.testing.assert_allclose(a.delta_wrench, M @ a.thrust - W, rtol=0, atol=5e-14)
    assert n_sat > 50  # a guard: the draws do hit the limits (seeded: 84 of 200)


def test_priority_equals_clip_inside_the_limits_and_keeps_torque_outside():
    v = Hexarotor.betax()
    M, Mp, lo, hi = v.allocation_matrix, v.allocation_pinv, v.thrust_min, v.thrust_max
    inside = np.array([0.01, -0.02, 0.0, 0.3, 0.0, v.mass * 9.81])
    a, b = (allocate(M, Mp, lo, hi, inside, mode=m) for m in ("clip", "priority"))
    np.testing.assert_array_equal(a.thrust, b.thrust)
    # 10 N forward at hover, beyond the ~9.6 N the rotors can give, with a small
    # roll and yaw torque: rotor 5 clips.  (A pure force clips an opposite pair,
    # whose torques cancel: clip then loses no torque either.)
    W = np.array([0.2, 0.0, 0.3, 10.0, 0.0, v.mass * 9.81])
    c, p = (allocate(M, Mp, lo, hi, W, mode=m) for m in ("clip", "priority"))
    assert np.any(c.saturated_low | c.saturated_high)
    # clipping twists the vehicle (observed 0.21 N m lost); the priority allocation
    # loses far less: with one rotor at its limit the ratio is set by the geometry
    # and TORQUE_WEIGHT, observed 0.163 (exact arithmetic, no noise)
    assert np.linalg.norm(c.delta_wrench[:3]) > 0.1
    assert np.linalg.norm(p.delta_wrench[:3]) < 0.2 * np.linalg.norm(c.delta_wrench[:3])
    assert np.all(p.thrust >= lo - 1e-12) and np.all(p.thrust <= hi + 1e-12)


def test_allocation_mode_is_validated():
    v = Hexarotor.betax()
    with pytest.raises(ValueError, match="allocation must be one of"):
        allocate(v.allocation_matrix, v.allocation_pinv, v.thrust_min, v.thrust_max,
                 np.zeros(6), mode="qp")  # fmt: skip


# ------------------------------------------------------------ the tank
def _ideal_stiffness_step(T0):
    """An ideal run whose isotropic K_t steps from 10 to 30 N/m at the first tick,
    the vehicle 0.2 m from its set-point."""
    res, sim = _run(
        "free-flight",
        duration=0.5,
        ideal="true",
        **{
            "controller.K_t": "[10,10,10]",
            "controller.tank.enabled": "true",
            "controller.tank.initial": str(T0),
            "controller.tank.min": "0.1",
            "controller.tank.max": "50",
            "reference.keyframes": "[{t=0.0, position=[0.2,0,1.5]}, {t=0.01, position=[0.2,0,1.5], "
            "K_t=[30,30,30]}]",
            "initial.position": "[0,0,1.5]",
        },
    )
    return res.to_pandas(), sim


def test_the_tank_pays_a_stiffness_step_by_the_closed_form():
    """ΔV = ½ Δk |ξ|² for an isotropic stiffness change (33), ξ the position of
    Ψ_CS in Ψ_D at the tick (ideal loop: the estimate is the state)."""
    d, sim = _ideal_stiffness_step(T0=5.0)
    row = d[np.isclose(d.t, 0.01)].iloc[0]
    xi = np.array([row.x - 0.2, row.y, row.z - 1.5])
    expected = 0.5 * 20.0 * xi @ xi
    # the closed form against the code: double round-off (ξ is recomputed here
    # from the logged position), observed 2.8e-16 relative for both
    assert row.ctrl_tank_ref == pytest.approx(expected, rel=3e-15)
    assert row.ctrl_Kt_0 == 30.0 and row.ctrl_Kt_4 == 30.0
    # the loop's own account of the potential jump (E_ref) agrees
    assert row.E_ref == pytest.approx(expected, rel=3e-15)


def test_a_tank_that_cannot_pay_moves_the_stiffness_part_way():
    """With T(0) − T_min below the cost, K* stops where ½ (K* − 10) |ξ|² = T(0) − T_min."""
    d, _ = _ideal_stiffness_step(T0=0.2)
    row = d[np.isclose(d.t, 0.01)].iloc[0]
    xi2 = (row.x - 0.2) ** 2 + row.y**2 + (row.z - 1.5) ** 2
    k_star = 10.0 + 2.0 * (0.2 - 0.1) / xi2
    assert 10.0 < row.ctrl_Kt_0 < 30.0
    # bisection: 24 halvings of the 20 N/m move, 1.2e-6 N/m; observed 2.4e-6 N/m (1.6e-7)
    assert row.ctrl_Kt_0 == pytest.approx(k_star, rel=1e-6)
    # what one halving leaves unpaid, ½ 1.2e-6 |ξ|² ≈ 2.4e-8 J; observed 1.0e-8 J
    assert row.ctrl_tank == pytest.approx(0.1, abs=1e-7)
    assert d.ctrl_tank.min() >= 0.1 - 1e-12  # a spec (T_min), to round-off


def _ledger_residual(d, T0):
    flows = d.ctrl_tank_damp - d.ctrl_tank_mismatch - d.ctrl_tank_sat - d.ctrl_tank_ref
    flows = flows - d.ctrl_tank_spill + d.ctrl_tank_unpaid
    return float(np.max(np.abs(d.ctrl_tank - (T0 + flows))))


def test_wall_push_stiff_stays_at_the_force_limit_with_the_tank_in_bounds():
    """The built-in wall-push-stiff (K_t = 20, tank and its governor, priority) over
    its full 160 s: it does not diverge, the force settles at the governor's limit,
    the tank stays in [T_min, T_max] and pays everything (no unpaid energy), its
    ledger closes, and the exact energy balance closes as tightly as the paper's runs."""
    res, sim = _run("wall-push-stiff")
    assert res.ok, res.reason()
    d = res.to_pandas()
    # a spec ([T_min, T_max]) to round-off; observed [1.04, 5.02] J
    assert d.ctrl_tank.min() >= 0.1 - 1e-12 and d.ctrl_tank.max() <= 10.0 + 1e-12
    assert d.ctrl_tank_unpaid.iloc[-1] == 0.0
    # the ledger is a sum of the logged flows: round-off over 16 000 ticks, observed 4.3e-14 J
    assert _ledger_residual(d, 5.0) < 4e-13
    late = d[d.t > 140]
    # README: the force settles at 12.5 N (the static limit is ~9.6 N at level
    # attitude, more with the 15° yield); seeded, deterministic: observed mean 12.54 N
    assert 12.3 < late.force_normal.mean() < 12.8
    assert late.force_normal.min() > 5.0  # a spec, contact is kept; observed min 12.4 N
    s = res.summary()
    # RKMK4 at h = 1 ms; README: 1.2e-8 J, 3.0e-9 of max H_cl; observed 3.0e-9
    assert s["energy_balance_relative"] < 1e-8
    # the tank's estimate of the set-point energy agrees with the loop's exact E_ref
    # (README: to 0.02 %; estimate against truth, noise and latency apart); observed 0.017 %
    assert d.ctrl_tank_ref.iloc[-1] == pytest.approx(d.E_ref.iloc[-1], rel=1e-3)


def test_without_the_tank_and_priority_the_stiff_push_diverges():
    """The failure wall-push-stiff fixes (issue [2/6]): the paper's clip, no tank."""
    res, _ = _run(
        "wall-push-stiff",
        **{"controller.tank.enabled": "false", "vehicle.allocation": "clip"},
    )
    assert not res.ok and "diverged" in res.reason()


def test_tank_parameters_are_validated():
    from phuav.control.ebpbc import EBPBC

    eb = EBPBC(K_t=[12] * 3, K_o=[1, 2, 3], K_d=[1] * 6, mass=1.5)
    with pytest.raises(ValueError, match="min <= initial <= max"):
        TankEBPBC(ebpbc=eb, initial=20.0, min=0.1, max=10.0)
    with pytest.raises(ValueError, match="finite energy > 0"):
        TankEBPBC(ebpbc=eb, initial=1.0, min=0.0, max=10.0)
    from phuav.app.schema import ScenarioError

    with pytest.raises(ScenarioError, match="controller.tank needs min <= initial <= max"):
        load_scenario("wall-push-stiff", overrides=["controller.tank.initial=50"])


def test_tank_state_is_logged_with_one_column_per_flow():
    names = TANK_STATE.entry_names()
    for f in ["tank"] + FLOWS:
        assert f in names


# ------------------------------------------------------------ contact loss
def _contact_loss(tank):
    from phuav.sim.results import contact_loss_metrics

    res, sim = _run("contact-loss", **{"controller.tank.enabled": tank})
    w = sim.environment.wall
    r_E = sim.vehicles[0].H_B_E[:3, 3]
    return res, contact_loss_metrics(res, w.until, w.point, w.normal, r_E)


def test_contact_loss_keeps_the_balance_and_the_tank_bounds_the_lurch():
    """The wall gives way at t = 80 s while the tip pushes ~8 N.  The exact balance
    stays closed across the loss (its stored ½ k d² is booked in E_contact); with
    the 3 J tank the spring held at most what the tank let in, and the lurch is
    smaller than without the tank (README: 2.60 against 4.33 J held; peak speed
    0.92 against 1.04 m/s)."""
    on, m_on = _contact_loss("true")
    off, m_off = _contact_loss("false")
    for res in (on, off):
        assert res.ok, res.reason()
        # RKMK4 at h = 1 ms; README: 1.4e-8 J (1.9e-8 J without the tank); observed
        # 4.8e-9 / 4.4e-9 of max H_cl, 2x under the bound (seeded, deterministic)
        assert res.summary()["energy_balance_relative"] < 1e-8
        d = res.to_pandas()
        assert d[d.t >= 80.0].force_normal.max() == 0.0  # no wall after the loss
        assert d[d.t >= 80.0].V_wall.max() == 0.0
    d = on.to_pandas()
    before = d[(d.t > 70) & (d.t < 80)]
    # README: 8.3 N; seeded, deterministic: observed 8.34 N
    assert 8.1 < before.force_normal.mean() < 8.6
    # the spring can hold no more than T(0) − T_min (+ damping refills, tiny here)
    assert m_on["spring_energy_before_J"] <= 3.0 - 0.1 + d.ctrl_tank_damp[d.t < 80].iloc[-1]
    # ½ K_t d², less the wall's 1 mm give and the residual spring motion: observed 4.4e-4
    assert m_off["spring_energy_before_J"] == pytest.approx(0.5 * 12.0 * 0.85**2, rel=3e-3)
    # README: 2.90 against 4.33 J, a ratio of 0.669 (deterministic); 0.7 is 5 % above it
    assert m_on["spring_energy_before_J"] < 0.7 * m_off["spring_energy_before_J"]
    assert m_on["peak_speed_after_m_s"] < m_off["peak_speed_after_m_s"]
    # the lurch spends the spring: its kinetic energy never exceeds what it held
    for m in (m_on, m_off):
        assert m["peak_kinetic_energy_after_J"] < m["spring_energy_before_J"]
        # the tip goes through where the wall was (README: 0.866 / 0.867 m)
        assert m["overshoot_past_wall_m"] > 0.8


# ------------------------------------------------------------ latency
@pytest.mark.parametrize("latency", [0.02, 0.03])
def test_latency_that_diverges_the_paper_s_loop_is_held_by_the_tank(latency):
    """wall-push with 20 ms (paper's controller: diverges at first contact, 19.4-23.3 s)
    and 30 ms (20.5-31.7 s, README) of latency: with the tank and the priority allocation it
    finishes and keeps the contact; the passivity controller scaled the damping
    down to do it, and the balance still closes."""
    res, _ = _run(
        "wall-push",
        **{
            "sensing.latency": str(latency),
            "controller.tank.enabled": "true",
            "vehicle.allocation": "priority",
        },
    )
    assert res.ok, res.reason()
    d = res.to_pandas()
    # contact kept from the push on (README: lost 0.15-0.3 % of the ticks, bounces;
    # observed 0.26 % / 0.15 %)
    assert (d[d.t > 40].force_normal <= 0.5).mean() < 0.01
    assert d.ctrl_beta.min() < 0.5  # a guard: the damping was scaled down (to 0.1)
    # the governor holds the push where its static demand reaches the rotors' limit
    # less the 0.2 N margin (the commanded 10.2 N is beyond the ~9.6 N they give):
    # observed 9.43 / 9.56 N (seeded, deterministic)
    assert 9.2 < d[d.t > 140].force_normal.mean() < 9.8
    # RKMK4 at h = 1 ms with the motor transients latency excites: observed 1.3e-7 / 9.3e-8
    assert res.summary()["energy_balance_relative"] < 1e-6


@pytest.mark.parametrize("name", ["wall-push", "free-flight"])
def test_the_passivity_controller_does_not_act_in_nominal_runs(name):
    """The paper's push (10 ms latency) and the free-flight recovery from a 90°
    attitude error (the fastest nominal transient): the observer's recent
    generation stays below g_max, β is 1 throughout, and the run is the plain
    EB-PBC's but for the set-point the tank pays."""
    res, _ = _run(name, duration=60.0 if name == "wall-push" else None,
                  **{"controller.tank.enabled": "true"})  # fmt: skip
    d = res.to_pandas()
    assert d.ctrl_beta.min() == 1.0
    # a spec: g_max = 0.15 J is the observer's threshold; observed 0.070 J / 0.0012 J
    assert d.ctrl_gen.max() < 0.15


class _NegativeDamper:
    """An environment that pumps energy in: the force +c v at the tip."""

    def __init__(self, c, r_E):
        self.c, self.r = c, np.asarray(r_E)

    def wrench(self, t, H, T):
        w, v = T[..., :3], T[..., 3:]
        f = self.c * (v + np.cross(w, self.r))
        return np.concatenate([np.cross(self.r, f), f], axis=-1)


def _pumped(c, tank="true"):
    """free flight from rest at the set-point with a small twist, a negative damper
    of c N s/m at the tip, 10 s."""
    import dataclasses

    from phuav.model.environment import Environment

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = load_scenario("free-flight", overrides=[
            f"controller.tank.enabled={tank}", "initial.position=[0,0,0]",
            "initial.rpy_deg=[0,0,0]", "initial.twist=[0,0,0.3,0.2,0,0]",
        ])  # fmt: skip
        sim, H0, T0 = build(sc)
    r_E = sim.vehicles[0].H_B_E[:3, 3]
    sim = dataclasses.replace(sim, environment=Environment(external=_NegativeDamper(c, r_E)))
    return sim.run(10.0, H0=H0, T0=T0)


def test_a_negative_damper_cannot_raise_the_energy_beyond_what_it_supplies():
    """Passivity at the port: from rest at the set-point with a small twist, a
    negative damper at the tip (3 N s/m, below the damping injection) pumps
    energy in; the closed loop's energy plus the tank's never grows by more than
    the source supplied (E_ext), to integration error."""
    res = _pumped(3.0)
    assert res.ok, res.reason()
    d = res.to_pandas()
    assert d.E_ext.iloc[-1] > 0.02  # a guard: the source did pump (observed 0.028 J)
    grown = (d.energy - d.energy.iloc[0]) + (d.ctrl_tank - d.ctrl_tank.iloc[0])
    # to integration error: this run's balance closes to 4.7e-11 J (RKMK4, h = 1 ms);
    # observed max 0 (at t = 0; −7e-9 J at the first tick, then the damping's slack)
    assert float((grown - d.E_ext).max()) <= 5e-10


@pytest.mark.parametrize("tank", ["true", "false"])
def test_a_stronger_negative_damper_wins_with_or_without_the_tank(tank):
    """The README's limit of the passivity controller: "At 6 N s/m the held source
    blows the vehicle away in 1.4 s, with or without the tank" (observed 1.39 s
    and 1.42 s; checked to the quoted digits)."""
    res = _pumped(6.0, tank)
    assert not res.ok and "diverged" in res.reason()
    assert abs(res.end_time(0) - 1.4) <= 0.05


def test_delay_beyond_the_history_is_refused():
    from phuav.control.ebpbc import EBPBC
    from phuav.control.tank import MAX_DELAY_TICKS, Observer

    eb = EBPBC(K_t=[12] * 3, K_o=[1, 2, 3], K_d=[1] * 6, mass=1.5)
    with pytest.raises(ValueError, match="tank delay must be a whole number"):
        TankEBPBC(ebpbc=eb, observer=Observer(delay=MAX_DELAY_TICKS + 1))


# ------------------------------------------------------------ the governor
def _rot(axis, th):
    """Rodrigues' rotation by th about the unit axis (numpy, from its formula)."""
    k = np.asarray(axis, dtype=float)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def _demand(veh, R_D, p_D, pos, k, m_hat, r_E, margin=0.2):
    """The static demand of docs/model.md §3.8 from its hand derivation: at rest
    with Ψ_CS at ``pos`` and the set-point's attitude R_D, an isotropic spring k
    pulls with f = −k ξ, ξ = R_Dᵀ (pos − p_D), through the lever r_E of Ψ_CS, and
    gravity is compensated at the CoM; λ = pinv(M) W (numpy's pseudo-inverse).
    Returns the largest violation of the thrust box less the margin, and the
    demand's force in the world frame."""
    from phuav.model.constants import GRAVITY

    f_s = -k * (R_D.T @ (pos - p_D))
    f = f_s + m_hat * GRAVITY * R_D.T @ np.array([0.0, 0.0, 1.0])
    W = np.concatenate([np.cross(r_E, f_s), f])
    lam = np.linalg.pinv(veh.allocation_matrix) @ W
    v = max(np.max(veh.thrust_min + margin - lam), np.max(lam - veh.thrust_max + margin))
    return v, R_D @ f


def _pose(row, name):
    R = np.array([row[f"ctrl_{name}_{j}"] for j in range(9)]).reshape(3, 3)
    return R, np.array([row[f"ctrl_{name}_{9 + j}"] for j in range(3)])


@pytest.fixture(scope="module")
def stiff50():
    return _run("wall-push-stiff", **{"controller.K_t": "[50,50,50]"})


def test_the_governor_s_demand_is_the_hand_derived_static_wrench(stiff50):
    """The logged ``gov_v`` at every 50th tick of the K_t = 50 N/m push (noisy
    estimate, the governor active from t ≈ 48 s on) against the hand derivation:
    the estimated pose the tick saw (``ctrl_prev``), the virtual set-point it
    started from (the tick before's ``ctrl_sp``).  Double round-off of a 20 N
    wrench through a 6x6 inverse, observed 7.3e-14 N."""
    res, sim = stiff50
    d = res.to_pandas()
    veh = sim.vehicles[0]
    r_E = veh.H_B_CS_tip[:3, 3]
    assert np.array_equal(veh.H_B_CS_tip[:3, :3], np.eye(3))  # Ψ_CS has Ψ_B's axes
    worst, active = 0.0, 0
    for i in range(1, len(d), 50):
        row, before = d.iloc[i], d.iloc[i - 1]
        R, p = _pose(row, "prev")
        R_D, p_D = _pose(before, "sp")
        v, _ = _demand(veh, R_D, p_D, p + R @ r_E, 50.0, veh.mass, r_E)
        worst = max(worst, abs(v - row.ctrl_gov_v))
        active += bool(row.ctrl_gov_s < 1.0)
    assert worst < 5e-13
    assert active > 100  # a guard: the governor held the set-point (observed 223 of 320)


def test_a_stiff_spring_is_held_at_the_force_limit(stiff50):
    """Issue [2/6] item 5: K_t = 50 N/m (42 N asked at the end of the ramp) pushes
    at the force limit and stays there.  The governor stops the virtual set-point
    where its static demand is at the limit (gov_v within noise of 0 against the
    ±3.5 N it spans on the way), the yield pitches the push by its 15° cap, and
    the force plateaus above the ~9.6 N of the level attitude."""
    res, _ = stiff50
    assert res.ok, res.reason()
    d = res.to_pandas()
    late = d[d.t > 100]
    # the set-point's demand held at the margin: the estimate's noise at 50 N/m
    # moves it by ~0.03 N; observed 0.05–0.15 N
    assert late.ctrl_gov_v.abs().max() < 0.3
    assert late.ctrl_gov_s.max() == 0.0  # the commanded ramp is held back throughout
    # the yield at its cap, 15° (a spec, to round-off)
    assert np.degrees(late.ctrl_att_yield).min() == pytest.approx(15.0, abs=1e-9)
    # README: 12.7 N; deterministic (seeded): observed mean 12.74 N
    assert 12.5 < late.force_normal.mean() < 13.1
    assert late.force_normal.std() < 0.2  # a plateau, not a bounce (observed 0.04 N)
    assert d.ctrl_tank.min() >= 0.1 - 1e-12 and d.ctrl_tank_unpaid.iloc[-1] == 0.0
    assert _ledger_residual(d, 5.0) < 4e-13  # round-off over 16 000 ticks; observed 3.8e-14
    # RKMK4 at h = 1 ms; observed 2.4e-7 of max H_cl (the issue's bound: 1e-6)
    assert res.summary()["energy_balance_relative"] < 1e-6


def test_the_yield_is_the_smallest_turn_that_makes_the_demand_feasible():
    """The ideal tilted hover at 25° in a steady 1 m/s wind (no gusts): at the
    margin rotors 1 and 4 cannot push back, the yield settles, and it is the root
    of the hand-derived demand's violation v(θ) = 0 along the turn of the thrust
    axis toward the demand's force (scipy's brentq; the controller bisects to
    2⁻²⁴ of the 15° cap, 1.6e-8 rad); the position error is the drag over the
    spring, (c₁ w + c₂ w²)/K_t, as an unsaturated spring holds it."""
    from scipy.optimize import brentq

    res, sim = _run("tilted-hover", **{
        "ideal": "true", "environment.wind.mean": "[0,-1.0,0]",
        "environment.wind.gust_std": "0.0", "controller.tank.enabled": "true",
        "vehicle.allocation": "priority",
    })  # fmt: skip
    assert res.ok, res.reason()
    d = res.to_pandas()
    veh = sim.vehicles[0]
    row, before = d.iloc[-1], d.iloc[-2]
    R_r = _rot([1.0, 0.0, 0.0], np.radians(25.0))  # the commanded attitude
    _, p = _pose(row, "prev")
    _, p_D = _pose(before, "sp")
    zero = np.zeros(3)
    v0, f_w = _demand(veh, R_r, p_D, p, 12.0, veh.mass, zero)
    assert v0 > 0.0  # a guard: infeasible at the commanded attitude (observed 0.30 N)
    n = np.cross(R_r[:, 2], f_w)
    n /= np.linalg.norm(n)
    theta = brentq(lambda th: _demand(veh, _rot(n, th) @ R_r, p_D, p, 12.0, veh.mass, zero)[0],
                   0.0, np.radians(15.0), xtol=1e-14)  # fmt: skip
    np.testing.assert_allclose([row[f"ctrl_att_axis_{j}"] for j in range(3)], n, atol=1e-12)
    assert row.ctrl_att_yield == pytest.approx(theta, abs=1e-7)  # observed 1.1e-8 rad
    assert row.ctrl_att_yield == before.ctrl_att_yield  # settled
    drag = 0.4 * 1.0 + 0.06 * 1.0**2  # the scenario's drag coefficients
    # the spring's static balance against the drag: observed to 6e-17 m
    assert row.y - row.y_d == pytest.approx(-drag / 12.0, abs=1e-14)


def test_the_stronger_wind_is_held_within_a_metre():
    """Issue [2/6] item 5: the tilted hover at 25° in 0.5 m/s of wind and 0.5 m/s
    of gusts, seeds 0–11, with the tank and the priority allocation: every seed
    drifts less than 1 m (observed 0.08–0.21 m; the paper's controller 0.8–11.5 m),
    by giving up attitude (the yield, observed at most 9.0°, within its 15° cap)."""
    worst, most = 0.0, 0.0
    for seed in range(12):
        res, _ = _run("tilted-hover", seed=str(seed), **{
            "environment.wind.mean": "[0,-0.5,0]", "environment.wind.gust_std": "0.5",
            "controller.tank.enabled": "true", "vehicle.allocation": "priority",
        })  # fmt: skip
        assert res.ok, res.reason()
        worst = max(worst, res.summary()["max_position_error_m"])
        most = max(most, float(np.degrees(res.to_pandas().ctrl_att_yield.max())))
    assert worst < 1.0
    assert 0.0 < most <= 15.0 + 1e-9


def test_a_retreat_that_cannot_cover_the_deficit_refills_the_tank_to_its_floor():
    """docs/model.md §3.8: when even a full retreat (V* = 0) releases less than the
    deficit, the rest is booked as ``tank_unpaid`` and T is T_min, so the ledger
    still closes.  A push that the sampled loop loses (wall-push-stiff pitched by
    a 20° yield with 30 ms of latency: lost at t = 140-160 s in 13 of 15 runs
    perturbed by picometres, README) drives the tank
    there: the ledger closes to round-off of the thousands of joules it books,
    and the tank is never below T_min."""
    from test_readme_numbers import lost, perturbed_runs

    # when (and whether) it is lost is chaotic: the first of the perturbed runs that is
    runs = perturbed_runs("wall-push-stiff", ["sensing.latency=0.03",
                                              "controller.tank.max_yield_deg=20"])  # fmt: skip
    res = next((r for r in runs if lost(r)), None)
    # a guard: the run this test needs (observed: the unperturbed one, lost at 141.8 s
    # on the AMD VM)
    assert res is not None
    d = res.to_pandas()
    assert d.ctrl_tank_unpaid.iloc[-1] > 100.0  # a guard (observed 7.4e3 J)
    # round-off of sums of ~7e3 J over 14 000 ticks; observed 3.8e-10 J (5e-14 of
    # what it books; the refill this test checks would be off by the deficit)
    assert _ledger_residual(d, 5.0) < 3e-9
    assert d.ctrl_tank.min() >= 0.1 - 1e-12


def test_governor_parameters_are_validated():
    from phuav.app.schema import ScenarioError
    from phuav.control.ebpbc import EBPBC
    from phuav.control.tank import Governor

    eb = EBPBC(K_t=[12] * 3, K_o=[1, 2, 3], K_d=[1] * 6, mass=1.5)
    v = Hexarotor.betax()
    with pytest.raises(ValueError, match="tank governor margin must be in"):
        TankEBPBC(ebpbc=eb, governor=Governor(v, margin=9.0))
    with pytest.raises(ValueError, match="max_yield_deg must be an angle in"):
        TankEBPBC(ebpbc=eb, governor=Governor(v, max_yield_deg=120.0))
    with pytest.raises(ValueError, match="yield_rate_deg must be a rate"):
        TankEBPBC(ebpbc=eb, governor=Governor(v, yield_rate_deg=float("nan")))
    with pytest.raises(ScenarioError, match="controller.tank.margin"):
        load_scenario("wall-push-stiff", overrides=["controller.tank.margin=-1"])
    # beyond the thrust range: refused by the governor, named as the scenario's field
    with pytest.raises(ScenarioError, match=r"controller\.tank\.margin must be in \[0, 8\.42\) N"):
        build(load_scenario("wall-push-stiff", overrides=["controller.tank.margin=9"]))
