"""A mutation score for the test suite (``make mutate``; issue [4b/6] item 3).

Each mutation below changes one equation of phuav (a sign, a dropped term, a
swapped index, a wrong constant) in a copy of the checkout and runs the tests
that should see it.  A mutant the tests fail on is *killed*; one they pass is a
*survivor*: either the suite cannot see that equation, or the change is
equivalent (then its entry says why, and it is not counted).

    python tools/mutate.py               # every mutation (~1 min each: numba recompiles)
    python tools/mutate.py --quick       # five, one per area, each on one fast test (CI)
    python tools/mutate.py --only drag_sign,motor_tau
    python tools/mutate.py --list
    python tools/mutate.py --jobs 1      # one mutant at a time (default: one per CPU)

The short form (``--quick``, run by ``tests/test_mutate.py`` in CI) takes the
five entries named in ``QUICK``, one each in the allocation, the controller,
the rigid body, the environment and the energy account, and runs for each only
its ``quick`` test: one test that kills it without compiling the closed loop
(a mutant's copy starts with an empty numba cache, and the loop's cold compile
is ~30 s), so the five and their control take ~30 s instead of ~6 min.  The
full form runs each mutant's whole test files.

Each ``old`` text must occur exactly once in its file: when the code moves,
the tool says which entry to update rather than testing nothing.  The copy
gets its own numba cache (the source hash changes anyway), so nothing here
touches the checkout or its cache.  The mutants are independent processes:
``--jobs`` of them run at once (one per CPU by default; each compiles on one
core), and their lines are printed in the list's order.  Exit status 0 when every non-equivalent
mutant is killed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from phuav.app.sweep.runner import _usable_cpus  # the CPUs this process may run on

ROOT = Path(__file__).resolve().parent.parent

#: the tests run against every mutant unless an entry names its own
REFS = "tests/test_references.py"


@dataclass(frozen=True)
class Mutation:
    name: str
    path: str  # under src/phuav/
    old: str
    new: str
    what: str
    tests: tuple[str, ...] = (REFS,)
    equivalent: str = ""  # why the change cannot be seen, if it cannot
    quick: str = ""  # one test that kills it fast (no closed-loop compile): --quick


M = Mutation
MUTATIONS = [
    # --------------------------------------------------------- the vehicle
    M("spin_reversed", "model/vehicle.py", "self.drag_ratio * self.spin * u",
      "-self.drag_ratio * self.spin * u", "every rotor's spin reversed (drag torque sign)",
      quick=f"{REFS}::test_the_betax_allocation_matrix_written_from_the_geometry"),
    M("arm_cross_swapped", "model/vehicle.py", "np.cross(xi, u) + self.drag_ratio",
      "np.cross(u, xi) + self.drag_ratio", "ξ × u written u × ξ in the allocation (12)"),
    M("clip_upper_removed", "model/vehicle.py", "lam[k] = min(max(s, lo), hi)",
      "lam[k] = max(s, lo)", "the upper thrust limit not applied"),
    M("clip_lower_zero", "model/vehicle.py", "lam[k] = min(max(s, lo), hi)",
      "lam[k] = min(max(s, 0.0), hi)", "the idle thrust clipped at 0 instead of λ_min"),
    M("pwm_halved", "model/vehicle.py",
      "p = 100.0 * (np.asarray(omega_cmd) - omega_idle)",
      "p = 50.0 * (np.asarray(omega_cmd) - omega_idle)", "PWM % halved"),
    M("motor_tau_doubled", "sim/kernel.py", "dwr[k] = (wcmd[k] - wr[k]) / tau if",
      "dwr[k] = (wcmd[k] - wr[k]) / (2.0 * tau) if", "the motor time constant doubled"),
    M("motor_thrust_linear", "sim/kernel.py", "lam = rot[k, R.k_f] * wr[k] * wr[k]",
      "lam = rot[k, R.k_f] * wr[k] * 920.0", "thrust linear in rotor speed"),
    # --------------------------------------------------------- rigid body (15)-(16)
    M("gravity_sign", "model/dynamics.py", "W[5] - mg * R[2, 2]", "W[5] + mg * R[2, 2]",
      "gravity along +z", ("tests/test_dynamics.py", REFS)),
    M("gyroscopic_dropped", "model/dynamics.py",
      "Pdot[0] = pw1 * w2 - pw2 * w1 + pv1 * v2 - pv2 * v1 + W[0]",
      "Pdot[0] = pv1 * v2 - pv2 * v1 + W[0]", "the gyroscopic term of Ṗ_ω,x dropped",
      ("tests/test_dynamics.py",),
      quick="tests/test_dynamics.py::test_momentum_rhs_matches_euler_equations"),
    M("coriolis_index", "model/dynamics.py", "Pdot[4] = pv2 * w0 - pv0 * w2 + W[4]",
      "Pdot[4] = pv2 * w0 - pv0 * w1 + W[4]", "a swapped index in (P_v)× ω",
      ("tests/test_dynamics.py",)),
    M("rk4_weights", "sim/kernel.py",
      "wr[k] += h / 6.0 * (wk[0, k] + 2.0 * wk[1, k] + 2.0 * wk[2, k] + wk[3, k])",
      "wr[k] += h / 6.0 * (wk[0, k] + 2.0 * wk[1, k] + wk[2, k] + 2.0 * wk[3, k])",
      "the RK4 weights of the rotor states swapped", ("tests/test_references.py",)),
    # --------------------------------------------------------- the EB-PBC (36)-(40)
    M("damping_diag_only", "control/ebpbc.py",
      "            s += c[C.K_d + 6 * i + j] * T[j]\n        out[i] -= s",
      "            s += c[C.K_d + 6 * i + j] * T[j] * (i == j)\n        out[i] -= s",
      "damping injection keeps only the diagonal of K_d",
      ("tests/test_controller.py", REFS)),
    M("damping_power_diag", "control/ebpbc.py",
      "r += c[C.K_d + 6 * i + j] * T[j]\n        s += T[i] * r",
      "r += c[C.K_d + 6 * i + j] * T[j] * (i == j)\n        s += T[i] * r",
      "the damping power keeps only the diagonal of K_d", (REFS,),
      quick=f"{REFS}::test_the_damping_power_is_the_full_quadratic_form"),
    M("gravity_comp_row", "control/ebpbc.py", "gD[2] = H_ID[2, 2] * mg",
      "gD[2] = H_ID[1, 2] * mg", "gravity compensation reads the wrong row of R^I_D",
      ("tests/test_controller.py",)),
    M("spring_force_half", "control/ebpbc.py", "W[3 + i] = -0.5 * (a[i] + b[i])",
      "W[3 + i] = -0.5 * a[i]", "the translational spring force (43) loses a term",
      ("tests/test_controller.py",)),
    M("tau_t2_sign", "control/ebpbc.py", "W[0] = t0 - 0.5 * (A[2, 1] - A[1, 2])",
      "W[0] = t0 + 0.5 * (A[2, 1] - A[1, 2])", "the sign of τ_t2 (45), x row",
      ("tests/test_controller.py",)),
    M("orient_torque_sign", "control/ebpbc.py", "t1 = -(A[0, 2] - A[2, 0])",
      "t1 = (A[0, 2] - A[2, 0])", "the sign of τ_o (42), y row", ("tests/test_controller.py",),
      quick="tests/test_controller.py::test_wrench_is_minus_gradient_of_potential"),
    # --------------------------------------------------------- environment
    M("friction_halved", "model/environment.py",
      "mu = env[E.mu] * Fn / math.sqrt(vt2n + eps * eps)",
      "mu = 0.5 * env[E.mu] * Fn / math.sqrt(vt2n + eps * eps)", "wall friction halved"),
    M("hc_damping_dropped", "model/environment.py", "Fn = d * (k + env[E.c] * ddot)",
      "Fn = d * k", "the Hunt–Crossley damping dropped",
      quick=f"{REFS}::test_the_wall_force_is_hunt_crossley"),
    M("hc_pulls", "model/environment.py", "            if Fn < 0.0:\n                Fn = 0.0",
      "            if Fn < -1e9:\n                Fn = 0.0", "the wall may pull (no max(0, ·))"),
    M("drag_quadratic_sign", "model/environment.py",
      "s = -(c1 + c2 * math.sqrt(r0 * r0 + r1 * r1 + r2 * r2))",
      "s = -(c1 - c2 * math.sqrt(r0 * r0 + r1 * r1 + r2 * r2))", "the quadratic drag's sign"),
    M("drag_linear_dropped", "model/environment.py",
      "s = -(c1 + c2 * math.sqrt(r0 * r0 + r1 * r1 + r2 * r2))",
      "s = -(c2 * math.sqrt(r0 * r0 + r1 * r1 + r2 * r2))", "the linear drag dropped"),
    M("gust_filter", "model/environment.py", "u[i] = a * u[i] + b * n[i]",
      "u[i] = a * u[i] + n[i]", "the gust filter's noise gain σ√(1 − a²) dropped"),
    # --------------------------------------------------------- sensing
    M("gust_corr", "model/environment.py",
      "self.a = float(np.exp(-dt / wind.correlation_time))",
      "self.a = float(np.exp(-0.1 * dt / wind.correlation_time))",
      "the gusts' correlation time 10x too long"),
    M("position_noise_10x", "model/sensing.py", "Hm[a, 3] += sig[1] * nz[j, a]",
      "Hm[a, 3] += 10.0 * sig[1] * nz[j, a]", "position noise 10x"),
    M("gyro_noise_off", "model/sensing.py", "Tm[a] += sig[2] * nz[j, a]",
      "Tm[a] += 0.0 * nz[j, a]", "gyro noise off"),
    M("attitude_noise_left", "model/sensing.py", "u[a] = sig[0] * nz[j, a]",
      "u[a] = 3.0 * sig[0] * nz[j, a]", "attitude noise 3x"),
    M("sensor_noise_10x", "model/environment.py", "z[3 * part + i] += sig[part] * nz[j, i]",
      "z[3 * part + i] += 10.0 * sig[part] * nz[j, i]", "force-sensor noise 10x"),
    # --------------------------------------------------------- energy account, statistics
    M("hcl_mass_term", "sim/results.py", "hcl = ek + c.Hp + (m - c.m_hat) * g * z",
      "hcl = ek + c.Hp", "the (m − m̂) g z term dropped from H_cl"),
    M("e_damp_dropped", "sim/kernel.py",
      "dacc[A.E_damp] = dissipation_of(law.fns, law.inp, law.p, law.x) if law.energy else 0.0",
      "dacc[A.E_damp] = 0.0", "E_damp never integrated",
      ("tests/test_closed_loop.py", REFS)),
    M("settling_tol_10x", "sim/results.py", "POS_TOL = 0.05", "POS_TOL = 0.5",
      "the settling tolerance 10x looser"),
    M("settling_att_tol", "sim/results.py", "ATT_TOL_DEG = 2.0", "ATT_TOL_DEG = 20.0",
      "the settling attitude tolerance 10x looser"),
    # --------------------------------------------------------- observer, tracking, force loop
    M("observer_no_integral", "model/sensing.py",
      "ob.r[a] = gain[a] * (ob.P[a] - ob.P0[a] - ob.I[a])",
      "ob.r[a] = gain[a] * (ob.P[a] - ob.P0[a])", "the momentum observer's integral dropped",
      ("tests/test_observer.py",)),
    M("feedforward_no_coriolis", "control/ebpbc.py", "out[i] = Jd - a[i] - b[i]",
      "out[i] = Jd", "the feedforward's C(P) T_r dropped (rotational rows)",
      ("tests/test_tracking.py",)),
    M("force_loop_sign", "control/force.py",
      "d = x[X.depth] + p[F_.dt] * p[F_.gain] * (F_star - Fn)",
      "d = x[X.depth] + p[F_.dt] * p[F_.gain] * (Fn - F_star)", "the force loop's error sign",
      ("tests/test_force.py",)),
    M("minjerk_coefficient", "model/reference.py", "c3 = (20.0 * h - (8.0 * v1",
      "c3 = (21.0 * h - (8.0 * v1", "a wrong quintic coefficient (min-jerk segments)",
      ("tests/test_trajectory.py",)),
    # --------------------------------------------------------- the tank's governor
    M("governor_margin_sign", "control/tank.py",
      "v = max(v, p[o + AL.lo] + m - lam, lam - p[o + AL.hi] + m)",
      "v = max(v, p[o + AL.lo] - m - lam, lam - p[o + AL.hi] - m)",
      "the governor's margin taken as slack (its sign)", ("tests/test_tank.py",)),
    M("yield_turns_away", "control/tank.py", "_cross_into(z, f, n)", "_cross_into(f, z, n)",
      "the yield turns the thrust axis away from the needed force", ("tests/test_tank.py",)),
    M("unpaid_not_refilled", "control/tank.py",
      "    T += xn[X.tank_unpaid] - x[X.tank_unpaid]\n", "",
      "a retreat's uncovered deficit booked but the tank not refilled to T_min",
      ("tests/test_tank.py",)),
]  # fmt: skip

#: the short form: one mutation per area, each with a test that needs no loop compile
QUICK = ("spin_reversed", "orient_torque_sign", "gyroscopic_dropped", "hc_damping_dropped",
         "damping_power_diag")  # fmt: skip


def _source(tree: Path, m: Mutation) -> str:
    """The text of the file ``m`` mutates in ``tree``, checked to hold ``m.old`` once."""
    text = (tree / "src" / "phuav" / m.path).read_text()
    n = text.count(m.old)
    if n != 1:
        raise SystemExit(
            f"mutation {m.name!r}: its text occurs {n} times in src/phuav/{m.path}; "
            "update the entry in tools/mutate.py to the code as it is now"
        )
    return text


def _apply(tree: Path, m: Mutation) -> None:
    text = _source(tree, m)
    (tree / "src" / "phuav" / m.path).write_text(text.replace(m.old, m.new))


def _run(m: Mutation | None, python: str, timeout: float, tests=None, quick=False):
    """(verdict, seconds, last line of pytest) of one mutant (None: the code as
    it is, whose tests must pass: the control); ``quick``: its ``quick`` test only."""
    t0 = time.perf_counter()
    name = m.name if m is not None else "control"
    with tempfile.TemporaryDirectory(prefix=f"phuav-mutant-{name}-") as tmp:
        tree = Path(tmp)
        shutil.copytree(ROOT / "src", tree / "src", ignore=shutil.ignore_patterns("__pycache__"))
        shutil.copytree(ROOT / "tests", tree / "tests",
                        ignore=shutil.ignore_patterns("__pycache__"))  # fmt: skip
        for name in ("pyproject.toml",):
            shutil.copy(ROOT / name, tree / name)
        if m is not None:
            _apply(tree, m)
        env = dict(os.environ, PYTHONPATH=str(tree / "src"), NUMBA_CACHE_DIR=str(tree / "cache"),
                   MPLBACKEND="Agg", PYTHONDONTWRITEBYTECODE="1")  # fmt: skip
        files = tests if m is None else (m.tests if not quick else (m.quick,))
        cmd = [python, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *files]
        try:
            p = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True,
                               timeout=timeout)  # fmt: skip
        except subprocess.TimeoutExpired:
            return "killed (timeout)", time.perf_counter() - t0, f"over {timeout:g} s"
    lines = [x for x in (p.stdout + p.stderr).strip().splitlines() if x.strip()]
    last = lines[-1] if lines else ""
    if p.returncode == 0:
        return "survived", time.perf_counter() - t0, last
    failed = [x.split(" ")[1] for x in lines if x.startswith("FAILED ")]
    if p.returncode == 1 and failed:  # a test's assertion saw it
        return "killed", time.perf_counter() - t0, failed[0].split("::")[-1]
    # an import, collection or compile error: the mutant broke the code, no test saw it
    return "error", time.perf_counter() - t0, last


def _verdict(k, n, m, verdict, dt, last):
    print(f"[{k:2d}/{n}] {m.name:22s} {verdict:9s} {dt:5.0f} s  {m.what}"
          + (f"  (by {last})" if verdict.startswith("killed") else ""), flush=True)  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="the five of QUICK, each on its one fast test (what CI runs)")  # fmt: skip
    ap.add_argument("--only", default="", help="comma-separated mutation names")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per mutant")
    ap.add_argument("--jobs", type=int, default=_usable_cpus(),
                    help="mutants run at once (default: one per CPU)")  # fmt: skip
    a = ap.parse_args(argv)
    if a.jobs < 1:
        raise SystemExit(f"--jobs must be 1 or more; got {a.jobs}")
    chosen = [m for m in MUTATIONS if m.name in QUICK] if a.quick else MUTATIONS
    if a.quick and ({m.name for m in chosen} != set(QUICK) or not all(m.quick for m in chosen)):
        raise SystemExit("QUICK names a mutation that is not in MUTATIONS or has no quick test")
    if a.only:
        names = set(a.only.split(","))
        unknown = names - {m.name for m in MUTATIONS}
        if unknown:
            raise SystemExit(f"unknown mutation(s): {', '.join(sorted(unknown))}; see --list")
        chosen = [m for m in MUTATIONS if m.name in names]
    if a.list:
        for m in chosen:
            print(f"{m.name:22s} src/phuav/{m.path:22s} {m.what}")
        return 0
    for m in chosen:  # every entry still matches the code, before anything runs
        _source(ROOT, m)
    files = sorted({t for m in chosen for t in ((m.quick,) if a.quick else m.tests)})
    killed, survivors, equivalent, errors = 0, [], [], []
    with concurrent.futures.ThreadPoolExecutor(max_workers=a.jobs) as pool:
        control = pool.submit(_run, None, sys.executable, a.timeout, files)
        runs = [pool.submit(_run, m, sys.executable, a.timeout, quick=a.quick) for m in chosen]
        verdict, dt, last = control.result()
        if verdict != "survived":  # the copy itself must pass, or every mutant looks killed
            for r in runs:
                r.cancel()
            raise SystemExit(f"the unmutated copy fails its tests ({last}); fix that first")
        print(f"control: the unmutated copy passes {', '.join(files)} ({dt:.0f} s)")
        print(f"{len(chosen)} mutations; each runs its tests on a fresh copy (numba compiles), "
              f"{a.jobs} at a time")  # fmt: skip
        results = (r.result() for r in runs)  # in the list's order, as each is done
        for k, (m, (verdict, dt, last)) in enumerate(zip(chosen, results), 1):
            _verdict(k, len(chosen), m, verdict, dt, last)
            if verdict.startswith("killed"):
                killed += 1
            elif verdict == "error":
                errors.append((m, last))
            elif m.equivalent:
                equivalent.append(m)
            else:
                survivors.append((m, last))
    scored = len(chosen) - len(equivalent)
    print(f"\nkill score: {killed}/{scored} non-equivalent mutants killed"
          + (f" ({len(equivalent)} equivalent, not counted)" if equivalent else ""))  # fmt: skip
    for m in equivalent:
        print(f"  equivalent: {m.name}: {m.equivalent}")
    for m, last in survivors:
        print(f"  SURVIVOR: {m.name} (src/phuav/{m.path}): {m.what}; tests said: {last}")
    for m, last in errors:
        print(f"  ERROR (not a kill: the mutant does not run; make it a real change): "
              f"{m.name}: {last}")  # fmt: skip
    return 0 if not survivors and not errors else 1


if __name__ == "__main__":
    sys.exit(main())
