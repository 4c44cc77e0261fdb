"""The open core: declared layouts, the controller interface, compiled controllers.

Expected values come from outside the code under test: the split PD law
written out in numpy from its docstring, a reference's twist by finite
differences of its poses, the sensed wrench from the logged contact force and
lever arm, the energy a stiffness step injects from the logged error.

Tolerances, each next to its assertion with the value observed: double round-off of
the same law in numpy and in numba (a few ulp, bounds ≈ 10× observed); the
closed-loop energy residual of RK4 at 1 ms (integration error, bounds ≈ 10×
observed); finite differences of the reference with step h (forward: truncation
h/2 |Ṫ|; central: round-off eps |T| / h); a regulation's final error (convergence,
10× observed).
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from phuav import EBPBC, Environment, Hexarotor, Keyframe, Schedule, Simulator, Wall, se3
from phuav._layout import Layout
from phuav.control.interface import (
    CONTROLLER_INPUT,
    ControllerSpec,
    PythonController,
    compile_controller,
)
from phuav.control.splitpd import SplitPD
from phuav.model.environment import ForceSensor
from phuav.sim import loop as L
from phuav.sim.results import LOG_COLUMNS, column_names, describe_column

SRC = Path(__file__).resolve().parent.parent / "src" / "phuav"


@pytest.fixture(scope="module")
def betax():
    return Hexarotor.betax()


def ebpbc(v, **kw):
    return EBPBC(
        K_t=[12, 12, 12], K_o=[0.8, 0.7, 0.5], K_d=[0.3] * 3 + [2.5] * 3, mass=v.mass, **kw
    )


# ------------------------------------------------------------------ layouts
def test_layout_offsets_are_derived_from_the_declaration():
    lay = Layout("demo", [("a", 1, "m"), ("B", 9, "N"), ("c", 3)])
    assert lay.idx == (0, 1, 10) and lay.size == 13
    assert lay.slice("B") == slice(1, 10)
    assert lay.units()["B"] == "N" and lay.names() == ["a", "B", "c"]
    with pytest.raises(ValueError, match="declares \\['a'\\] twice"):
        Layout("bad", [("a", 1), ("a", 2)])
    with pytest.raises(ValueError, match="size >= 1"):
        Layout("bad", [("a", 0)])


def test_packed_rows_have_the_sizes_their_layouts_declare(betax):
    from phuav.control.ebpbc import PARAMS as EP
    from phuav.model.environment import ENV
    from phuav.model.vehicle import ALLOCATION, allocation_rows
    from phuav.sim import kernel as K

    veh, rot = K.pack_vehicles([betax], 9.81)
    assert veh.shape == (1, K.VEHICLE.size) and rot.shape == (1, 6, K.ROTOR.size)
    assert Environment(wall=Wall()).params().shape == (ENV.size,)
    alm = allocation_rows(
        betax.allocation_matrix, betax.allocation_pinv, betax.thrust_min, betax.thrust_max
    )
    assert alm.shape == (6, ALLOCATION.size)
    assert ebpbc(betax).params.shape == (EP.size,)
    # the rows hold what the declaration names: J⁻¹ where "Jinv" says
    np.testing.assert_allclose(  # a copy of the same inverse: bit-equal observed
        veh[0, K.VEHICLE.slice("Jinv")].reshape(3, 3), np.linalg.inv(betax.J), rtol=1e-15
    )


def _n_params(fn: ast.FunctionDef) -> int:
    a = fn.args
    names = [x.arg for x in a.posonlyargs + a.args]
    n = len(names) + len(a.kwonlyargs) + bool(a.vararg) + bool(a.kwarg)
    return n - (1 if names[:1] in (["self"], ["cls"]) else 0)


def test_no_function_in_src_takes_more_than_12_parameters():
    too_many = []
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and _n_params(node) > 12:
                too_many.append(f"{path.relative_to(SRC)}:{node.lineno} {node.name}")
    assert not too_many, too_many


#: Module-level integer constants that are not offsets into a packed array.
NOT_OFFSETS = {
    "ST_OK", "ST_NONFINITE", "ST_UNBOUNDED",  # status codes
    "CONTACT_REFINE", "MAX_SUBSTEPS",  # the contact substep rule
    "_DISC_POINTS", "MAX_EMBED_BYTES", "_FORMAT",  # drawing, report and part-file settings
    "MAX_STIFFNESS_KEYFRAMES", "BISECTIONS", "MAX_DELAY_TICKS",  # the tank's table sizes
    "MAX_PRIORITY_ROTORS",  # the priority allocation's stack arrays
    "MAX_BREAKS",  # the force loop's target table size
    "WARM_KERNELS",  # the CLI's test for a warm numba cache
    "_ENDLESS",  # a Session's horizon in ticks (none)
    "_VEHICLE_KEY",  # the spawn key of a vehicle's random streams
    "MAX_ATTEMPTS",  # a sweep run's tries when its worker dies
    "COMPILE_GC_THRESHOLD",  # the garbage collector while phuav compiles
    "_SS_INIT_A", "_SS_MULT_A", "_SS_INIT_B", "_SS_MULT_B",  # numpy's SeedSequence hash
    "_SS_MIX_L", "_SS_MIX_R", "_M32",  # (simulator._seed_states)
    "_CHUNK",  # vehicles whose random streams are made together
}  # fmt: skip


def _int_valued(v) -> bool:
    if isinstance(v, ast.Constant):
        return isinstance(v.value, int) and not isinstance(v.value, bool)
    if isinstance(v, ast.Tuple):
        return all(_int_valued(e) for e in v.elts)
    if isinstance(v, ast.BinOp):
        return _int_valued(v.left) and _int_valued(v.right)
    return isinstance(v, ast.Call) and getattr(v.func, "id", "") == "range"


def test_no_hand_written_offset_constants_remain():
    """Offsets come from Layout declarations; a module-level name bound to an
    integer literal (or a tuple of them, or range) must be a known non-offset."""
    found = []
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.Assign) and _int_valued(node.value):
                for target in node.targets:
                    for name in ast.walk(target):
                        if isinstance(name, ast.Name) and name.id not in NOT_OFFSETS:
                            found.append(f"{path.relative_to(SRC)}:{node.lineno} {name.id}")
    assert not found, found


# ------------------------------------------------------------------ columns
def test_csv_columns_and_legend_come_from_the_declaration(betax, tmp_path):
    res = Simulator(betax, ebpbc(betax)).run(0.05)
    cols = res.columns()
    assert list(cols) == column_names(6)
    for name in cols:
        assert describe_column(name) is not None, name
    import json

    res.save(tmp_path)
    header = [h.strip('"') for h in (tmp_path / "log.csv").read_text().splitlines()[0].split(",")]
    assert header == column_names(6)
    units = json.loads((tmp_path / "metadata.json").read_text())["columns"]
    assert units["x"] == "m" and units["pwm_3"] == "%" and units["E_damp"] == "J"
    assert set(units) == set(header)
    assert len({c.name for c in LOG_COLUMNS}) > 20


# --------------------------------------------------------- SplitPD, compiled
def _splitpd_numpy(c: SplitPD, H, T, HD):
    """The split law of SplitPD's docstring, written out in numpy."""
    R, xi, RD, xiD = H[:3, :3], H[:3, 3], HD[:3, :3], HD[:3, 3]
    w, v = T[:3], T[3:]
    f_I = -c.K_p @ (xi - xiD) - c.K_v @ (R @ v) + c.mass * c.g * np.array([0, 0, 1.0])
    A = RD.T @ R
    e_R = 0.5 * np.array([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]])
    return np.concatenate([-c.K_R @ e_R - c.K_omega @ w, R.T @ f_I])


def test_splitpd_compiled_core_matches_its_formula():
    rng = np.random.default_rng(7)
    c = SplitPD(
        K_p=[[6, 1, 0], [1, 5, 0.5], [0, 0.5, 4]], K_v=[3, 2, 2.5], K_R=[2, 1.5, 1],
        K_omega=[0.4, 0.5, 0.3], mass=1.73,
    )  # fmt: skip
    for _ in range(20):
        H = se3.exp(rng.normal(size=6))
        HD = se3.exp(rng.normal(size=6))
        T = rng.normal(size=6)
        # numba against numpy, wrenches ≲ 30 (ulp 3.6e-15): observed 3.6e-15
        np.testing.assert_allclose(
            c.wrench(H, T, HD), _splitpd_numpy(c, H, T, HD), rtol=0, atol=3e-14
        )


def test_splitpd_energy_balance_closes_with_isotropic_attitude_gain(betax):
    """With K_R = k I the split law is the gradient of its potential plus dampers
    (SplitPD docstring): the closed-loop balance closes in the realistic loop."""
    c = SplitPD(K_p=[6, 6, 6], K_v=[4, 4, 4], K_R=[2, 2, 2], K_omega=[0.5] * 3, mass=betax.mass)
    assert c.has_potential
    H0 = se3.make_pose(se3.rpy_to_R(0.3, -0.2, 0.8), [0.6, -0.4, 0.3])
    res = Simulator(betax, c).run(10.0, H0=H0)
    s = res.summary()
    # converged from 0.8 m and 50° away: observed 2.0e-6 m after 10 s
    assert res.ok and s["final_position_error_m"] < 2e-5
    # RK4 at 1 ms on a 10 s transient: observed 2.9e-10 J, bound 10×; a wrong
    # potential or dissipation leaves a residual of order 0.1 J
    assert s["energy_balance_residual_J"] < 3e-9
    ideal = Simulator(betax, c, ideal=True).run(10.0, H0=H0)
    Hcl = ideal.series["H_cl"][:, 0]
    # (51): the ideal closed loop never gains energy.  Observed: H_cl falls at every
    # tick (from 2.6 J; the smallest fall is 8e-15 J); the bound allows round-off,
    # ≈ 20 ulp of H_cl(0)
    assert np.max(np.diff(Hcl)) < 1e-14


def test_splitpd_with_anisotropic_attitude_gain_has_no_closed_loop_balance(betax):
    c = SplitPD(K_p=[6, 6, 6], K_v=[4, 4, 4], K_R=[2, 1, 3], K_omega=[0.5] * 3, mass=betax.mass)
    assert not c.has_potential
    res = Simulator(betax, c).run(1.0, H0=se3.make_pose(xi=[0.2, 0, 0]))
    assert "balance" not in res.columns() and "energy_balance_residual_J" not in res.summary()
    assert np.isfinite(res.columns()["balance_phys"]).all()


# ----------------------------------------------- a user's compiled controller
def _pd_wrench(inp, p, x, W):
    """PD + gravity compensation with stiffness p[0] + x[0] (see the tests below)."""
    k = p[0] + x[0]
    H, T, HD = inp.H, inp.T, inp.H_ref
    for i in range(3):
        e = H[i, 3] - HD[i, 3]
        xidot = H[i, 0] * T[3] + H[i, 1] * T[4] + H[i, 2] * T[5]
        W[3 + i] = -k * e - p[1] * xidot
    W[5] += p[3] * p[4]
    f0, f1, f2 = W[3], W[4], W[5]
    for i in range(3):
        W[3 + i] = H[0, i] * f0 + H[1, i] * f1 + H[2, i] * f2
    for i in range(3):
        W[i] = -p[2] * T[i]  # rate damping only: the attitude is left free


def _pd_potential(inp, p, x):
    k = p[0] + x[0]
    V = 0.0
    for i in range(3):
        e = inp.H[i, 3] - inp.H_ref[i, 3]
        V += 0.5 * k * e * e
    return V


def _pd_dissipation(inp, p, x):
    H, T = inp.H, inp.T
    s = 0.0
    for i in range(3):
        xidot = H[i, 0] * T[3] + H[i, 1] * T[4] + H[i, 2] * T[5]
        s += p[1] * xidot * xidot + p[2] * T[i] * T[i]
    return s


def _step_stiffness(inp, p, x, W, x_next):
    """x = (extra stiffness, ticks): the stiffness steps by p[5] at t = 1 s."""
    x_next[0] = p[5] if inp.t >= 1.0 else 0.0
    x_next[1] = x[1] + 1.0


PD = compile_controller(
    _pd_wrench, update=_step_stiffness, potential=_pd_potential, dissipation=_pd_dissipation
)


def pd_spec(v, dk=0.0):
    return ControllerSpec(
        PD, [6.0, 4.0, 0.3, v.mass, 9.81, dk], state_names=("dk", "ticks"),
        gravity_mass=v.mass, name="test PD",
    )  # fmt: skip


def test_user_controller_state_is_updated_and_logged(betax):
    res = Simulator(betax, pd_spec(betax)).run(0.5, H0=se3.make_pose(xi=[0.3, 0, 0]))
    cols = res.columns()
    # the tick counter: the state logged at tick k is the one in force after that
    # tick's update (until the next tick), so it has been updated k + 1 times
    np.testing.assert_array_equal(cols["ctrl_ticks"], np.arange(len(cols["t"])) + 1)
    assert res.summary()["energy_balance_residual_J"] < 3e-11  # RK4, 0.5 s: observed 3.8e-12


def test_a_stiffness_step_is_paid_into_E_ref(betax):
    """The update raises the stiffness by dk at t = 1 s: the spring's energy jumps
    by ½ dk |e|² there (e the error at that tick, read from the log), which the
    loop books as E_ref; with it the closed-loop balance still closes."""
    dk = 5.0
    H0 = se3.make_pose(xi=[0.4, -0.2, 0.1])
    res = Simulator(betax, pd_spec(betax, dk)).run(3.0, H0=H0)
    c = res.columns()
    k = int(np.flatnonzero(c["ctrl_dk"] > 0)[0])  # first tick with the new stiffness
    e2 = c["x"][k] ** 2 + c["y"][k] ** 2 + c["z"][k] ** 2  # the set-point is the origin
    assert c["E_ref"][k - 1] == 0.0
    # the same ½ dk |e|² of the logged (exact) state: observed 2e-16 relative
    assert c["E_ref"][-1] == pytest.approx(0.5 * dk * e2, rel=2e-15, abs=0)
    assert res.summary()["energy_balance_residual_J"] < 1e-10  # RK4, 3 s: observed 1.8e-11


def test_a_python_controller_with_state_matches_the_compiled_one(betax):
    """The full Python form control(inp, x) -> (W, x_next) gives the trajectory of
    the same law compiled (to rounding: numpy and numba order sums differently)."""
    p = np.array([6.0, 4.0, 0.3, betax.mass, 9.81, 2.0])

    class PyPD:
        state_names = ("dk", "ticks")

        def control(self, inp, x):
            W = np.zeros((len(inp), 6))
            xn = np.empty_like(x)
            for i in range(len(inp)):
                H, T, HD = inp["H"][i], inp["T"][i], inp["H_ref"][i]
                k = p[0] + x[i, 0]
                f_I = -k * (H[:3, 3] - HD[:3, 3]) - p[1] * (H[:3, :3] @ T[3:])
                f_I[2] += p[3] * p[4]
                W[i, 3:] = H[:3, :3].T @ f_I
                W[i, :3] = -p[2] * T[:3]
                xn[i] = [p[5] if inp["t"][i] >= 1.0 else 0.0, x[i, 1] + 1.0]
            return W, xn

    H0 = se3.make_pose(xi=[0.4, -0.2, 0.1])
    a = Simulator(betax, pd_spec(betax, 2.0)).run(2.0, H0=H0).columns()
    b = Simulator(betax, PyPD()).run(2.0, H0=H0).columns()
    # 200 ticks of a stable loop: the round-off does not grow (observed 4.0e-15 at most)
    for name in ("x", "y", "z", "roll", "ctrl_dk", "ctrl_ticks"):
        np.testing.assert_allclose(b[name], a[name], rtol=0, atol=4e-14, err_msg=name)


def test_controller_errors_name_the_problem(betax):
    with pytest.raises(ValueError, match="potential and dissipation together"):
        compile_controller(_pd_wrench, potential=_pd_potential)

    def bad(inp, p, x, W):
        W[0] = inp.no_such_field

    with pytest.raises(TypeError, match="'bad' \\(wrench\\) does not compile"):
        compile_controller(bad)
    with pytest.raises(ValueError, match="x0 must have 2 values"):
        ControllerSpec(PD, [1.0] * 6, state_names=("a", "b"), x0=[0.0])
    with pytest.raises(TypeError, match="control\\(inp, x\\)"):
        Simulator(betax, object())
    law = ebpbc(betax)

    class ThreeArgument:  # the old protocol: wrench(H_IB, T_B, H_ID)
        def wrench(self, H, T, HD):
            return law.wrench(H, T, HD)

    assert isinstance(Simulator(betax, ThreeArgument())._python, PythonController)
    with pytest.raises(ValueError, match="needs a compiled controller"):
        Simulator(betax, ThreeArgument(), ideal=True)


# ----------------------------------------------------- the controller's inputs
def test_reference_twist_matches_finite_differences_of_its_poses():
    s = Schedule(
        [Keyframe(0.0), Keyframe(2.0, (1.0, -0.5, 0.3), (20.0, -10.0, 40.0)), Keyframe(4.0)]
    )
    h = 1e-6
    for t in (0.3, 1.1, 2.5, 3.7):
        tw = s.twists(t)
        # forward difference: truncation h/2 |Ṫ| ≈ 7.6e-8 (|Ṫ| ≤ 0.15), observed 7.6e-8
        fd = se3.log(se3.inv(s.poses(t)) @ s.poses(t + h)) / h  # body twist of Ψ_D
        np.testing.assert_allclose(tw[:6], fd, rtol=0, atol=3e-7)
        # central difference: round-off eps |T| / h ≈ 1e-10 (|T| ≤ 0.5), observed 3.1e-11
        rate = (s.twists(t + h)[:6] - s.twists(t - h)[:6]) / (2 * h)
        np.testing.assert_allclose(tw[6:], rate, rtol=0, atol=3e-10)
    np.testing.assert_array_equal(s.twists(5.0), 0.0)  # held after the last keyframe
    np.testing.assert_array_equal(Schedule([Keyframe(0.0), Keyframe(1.0, (1, 0, 0))],
                                           "step").twists(0.5), 0.0)  # fmt: skip


def test_controller_sees_the_reference_twist_and_the_sensed_wrench(betax):
    """Inputs as a Python controller receives them: the reference's twist (from the
    schedule) and, pressed on a noise-free wall sensor, the sensed wrench equal to
    the contact force on the vehicle moved to the CoM: f_B = Rᵀ F, τ_B = r_E × f_B."""
    law = ebpbc(betax, H_B_CS=betax.H_B_CS_tip)
    seen = []

    class Recorder:
        def control(self, inp, x):
            seen.append(inp.copy())
            return law.wrench(inp["H"], inp["T"], inp["H_ref"]), x

    ref = Schedule([Keyframe(0.0, (1.1, 0, 0)), Keyframe(1.0, (1.2, 0, 0))])
    wall = Wall(sensor=ForceSensor(noise_std=0.0, torque_noise_std=0.0))
    H0 = se3.make_pose(xi=[0.5 + 0.0005, 0, 0])  # the tip 0.5 mm into the wall (x > 1)
    res = Simulator(betax, Recorder(), reference=ref, environment=Environment(wall=wall)).run(
        0.5, H0=H0
    )
    rec = np.concatenate(seen)
    assert np.all(rec["has_ws"] == 1.0)
    # 0.1 m/s from the schedule's interpolation: observed 1.4e-16
    np.testing.assert_allclose(rec["T_ref"][10], [0, 0, 0, 0.1, 0, 0], rtol=0, atol=1e-15)
    s = res.series
    r_E = betax.H_B_E[:3, 3]
    ks = np.flatnonzero(s["contact"][:, 0, 0] > 1.0)
    assert len(ks) > 10
    for k in ks[:: max(1, len(ks) // 5)]:
        R = s["H"][k, 0, :3, :3]
        f_B = R.T @ s["contact"][k, 0, 4:7]
        W = np.concatenate([np.cross(r_E, f_B), f_B])
        assert np.linalg.norm(f_B) > 1.0  # really in contact
        # the same products in the loop (observed 2.2e-20); a few ulp of |W| ≲ 5
        np.testing.assert_allclose(rec["W_s"][k], W, rtol=0, atol=5e-15)
    free = []

    class Free:
        def control(self, inp, x):
            free.append(inp.copy())
            return law.wrench(inp["H"], inp["T"], inp["H_ref"]), x

    Simulator(betax, Free()).run(0.05)
    assert np.all(np.concatenate(free)["has_ws"] == 0.0)
    assert np.all(np.concatenate(free)["W_s"] == 0.0)
    assert CONTROLLER_INPUT.names[0] == "t"


def test_python_driven_and_fused_compiled_loops_agree_bit_for_bit(betax):
    """A compiled controller driven tick by tick from Python (a reference given as a
    function of time) computes exactly what the fused compiled loop computes."""
    c = ebpbc(betax)
    ref = Schedule([Keyframe(0.0), Keyframe(1.0, (0.3, 0.1, 0.0), (0, 0, 20))])
    H0 = se3.make_pose(xi=[0.2, 0, 0])
    fused = Simulator(betax, c, reference=ref).run(1.5, H0=H0)
    stepped = Simulator(betax, c, reference=lambda t: ref(t)).run(1.5, H0=H0)
    for key in ("H", "P", "acc", "W_des"):
        np.testing.assert_array_equal(stepped.series[key], fused.series[key], err_msg=key)
    assert L.run_block_serial is not None


def test_a_finished_run_leaves_no_arrays_held_by_the_drivers(betax):
    """The drivers' type cache (loop.Bound) holds a run's tuples only during the run,
    and a parallel batch leaves no thread behind (a sweep started later in the same
    process would otherwise start its workers as fresh interpreters)."""
    import threading

    c = ebpbc(betax)
    before = threading.active_count()
    Simulator(betax, c, n=3, parallel=True).run(0.1, record="summary")
    assert threading.active_count() == before
    Simulator(betax, c, reference=lambda t: np.eye(4)).run(0.05)
    for b in (L._run_block_bound, L.begin_serial, L.law_serial, L.end_serial):
        assert not b.seen, b.dispatcher
