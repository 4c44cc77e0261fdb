"""Your own controller at compiled speed: a PD with gravity compensation.

The controller is four plain Python functions with the signatures of
:mod:`phuav.control.interface`, compiled by numba and called by the simulator's
compiled loop through function pointers, exactly as the built-in EB-PBC is:

* ``wrench(inp, p, x, W)``: the body wrench (τ, f) into W;
* ``update(inp, p, x, W, x_next)``: the next controller state (here an
  integrator of the position error, logged as ``ctrl_ix`` ...);
* ``potential(inp, p, x)`` and ``dissipation(inp, p, x)``: the law's energy,
  so that the simulator's closed-loop energy balance checks the law.

The law, in Ψ_I for the position and Ψ_B for the attitude::

    f_I = −k_p e − k_v ξ̇ − k_i ∫e + m g ẑ,   f = Rᵀ f_I
    τ   = −k_R e_R − k_ω ω,                 e_R = ½ vee(R_Dᵀ R − Rᵀ R_D)

With k_i = 0 it is the gradient of V = ½ k_p |e|² + ½ k_R tr(I − R_Dᵀ R)
plus the dampers, and its energy balance closes; the integrator (k_i > 0)
adds power that V does not account for, so the example runs it with k_i = 0
for the balance and with k_i > 0 to show the controller's own state.

It runs N = 1000 vehicles with this controller and with the built-in EB-PBC
and prints their throughput; its last line is

    compiled controller: X.XX M vehicle-steps/s; built-in EB-PBC: Y.YY M vehicle-steps/s

Run: ``python examples/compiled_controller.py [--n 1000] [--duration 2] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _check import check  # examples/_check.py: an exception, not assert

import phuav
from phuav import EBPBC, Hexarotor, Simulator, se3
from phuav.control.interface import ControllerSpec, compile_controller

# p = (k_p, k_v, k_i, k_R, k_omega, m, g)
KP, KV, KI, KR, KW, M, G = range(7)


def pd_wrench(inp, p, x, W):
    H, T, HD = inp.H, inp.T, inp.H_ref
    for i in range(3):
        e = H[i, 3] - HD[i, 3]
        xidot = H[i, 0] * T[3] + H[i, 1] * T[4] + H[i, 2] * T[5]
        W[3 + i] = -p[KP] * e - p[KV] * xidot - p[KI] * x[i]  # f_I for now
    W[5] += p[M] * p[G]
    fx, fy, fz = W[3], W[4], W[5]
    for i in range(3):  # f = Rᵀ f_I
        W[3 + i] = H[0, i] * fx + H[1, i] * fy + H[2, i] * fz
    # e_R = ½ vee(A − Aᵀ), A = R_Dᵀ R
    a21 = HD[0, 2] * H[0, 1] + HD[1, 2] * H[1, 1] + HD[2, 2] * H[2, 1]
    a12 = HD[0, 1] * H[0, 2] + HD[1, 1] * H[1, 2] + HD[2, 1] * H[2, 2]
    a02 = HD[0, 0] * H[0, 2] + HD[1, 0] * H[1, 2] + HD[2, 0] * H[2, 2]
    a20 = HD[0, 2] * H[0, 0] + HD[1, 2] * H[1, 0] + HD[2, 2] * H[2, 0]
    a10 = HD[0, 1] * H[0, 0] + HD[1, 1] * H[1, 0] + HD[2, 1] * H[2, 0]
    a01 = HD[0, 0] * H[0, 1] + HD[1, 0] * H[1, 1] + HD[2, 0] * H[2, 1]
    W[0] = -p[KR] * 0.5 * (a21 - a12) - p[KW] * T[0]
    W[1] = -p[KR] * 0.5 * (a02 - a20) - p[KW] * T[1]
    W[2] = -p[KR] * 0.5 * (a10 - a01) - p[KW] * T[2]


def pd_update(inp, p, x, W, x_next):
    dt = 0.01  # the controller period of the scenario (100 Hz)
    for i in range(3):
        x_next[i] = x[i] + dt * (inp.H[i, 3] - inp.H_ref[i, 3])


def pd_potential(inp, p, x):
    H, HD = inp.H, inp.H_ref
    V = 0.0
    tr = 0.0
    for i in range(3):
        e = H[i, 3] - HD[i, 3]
        V += 0.5 * p[KP] * e * e
        tr += HD[0, i] * H[0, i] + HD[1, i] * H[1, i] + HD[2, i] * H[2, i]
    return V + 0.5 * p[KR] * (3.0 - tr)


def pd_dissipation(inp, p, x):
    H, T = inp.H, inp.T
    s = 0.0
    for i in range(3):
        xidot = H[i, 0] * T[3] + H[i, 1] * T[4] + H[i, 2] * T[5]
        s += p[KV] * xidot * xidot + p[KW] * T[i] * T[i]
    return s


def pd_potential_twice(inp, p, x):
    """A deliberate mistake: V with twice the position spring (the law is unchanged)."""
    H, HD = inp.H, inp.H_ref
    V = 0.0
    tr = 0.0
    for i in range(3):
        e = H[i, 3] - HD[i, 3]
        V += p[KP] * e * e  # ½ (2 k_p) |e|²
        tr += HD[0, i] * H[0, i] + HD[1, i] * H[1, i] + HD[2, i] * H[2, i]
    return V + 0.5 * p[KR] * (3.0 - tr)


FUNCTIONS = compile_controller(
    pd_wrench, update=pd_update, potential=pd_potential, dissipation=pd_dissipation
)
WRONG = compile_controller(
    pd_wrench, update=pd_update, potential=pd_potential_twice, dissipation=pd_dissipation
)


def pd_controller(mass, *, k_p=6.0, k_v=4.0, k_i=0.0, k_R=2.0, k_omega=0.5, g=9.81, fns=None):
    """The PD + gravity compensation as a ControllerSpec (its state: ∫e, m·s)."""
    return ControllerSpec(
        fns or FUNCTIONS,
        params=[k_p, k_v, k_i, k_R, k_omega, mass, g],
        state_names=("ix", "iy", "iz"),
        gravity_mass=mass,
        name="PD+g",
    )


def throughput(sim, duration, H0):
    sim.run(0.05, H0=H0, record="summary")  # warm-up: load or compile the loop
    t = time.perf_counter()
    res = sim.run(duration, H0=H0, record="summary")
    steps = sim.N * duration / sim.timing.physics_dt
    return res, steps / (time.perf_counter() - t) / 1e6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=2.0, help="s simulated per batch")
    ap.add_argument("--out", default="out/compiled-controller", help="folder for the PD+g run")
    a = ap.parse_args(argv)
    v = Hexarotor.betax()
    H0 = se3.make_pose(se3.rpy_to_R(0.0, 0.0, np.radians(30)), [0.5, -0.3, 0.2])

    # 1. one vehicle: it converges, and the closed-loop energy balance closes
    pd = pd_controller(v.mass)
    res = Simulator(v, pd).run(20.0, H0=H0)
    s = res.summary()
    print(f"PD+g, one vehicle: {res.reason()}; final position error "
          f"{s['final_position_error_m']:.2e} m; energy-balance residual "
          f"{s['energy_balance_residual_J']:.2e} J")  # fmt: skip
    # from (0.5, -0.3, 0.2) m the PD leaves 1.40e-11 m after 20 s, and the balance
    # closes to RKMK4's truncation error, 9.22e-11 J: both as printed (and quoted in
    # the README), to their last digit (deterministic: no noise in this run)
    check(res.ok and abs(s["final_position_error_m"] - 1.40e-11) <= 0.005e-11,
          "the PD+g run converges (1.40e-11 m)")  # fmt: skip
    check(abs(s["energy_balance_residual_J"] - 9.22e-11) <= 0.005e-11,
          "its energy balance closes (9.22e-11 J)")  # fmt: skip
    res.save(a.out)

    # 1b. the balance sees a law that its energy does not describe
    bad = Simulator(v, pd_controller(v.mass, fns=WRONG)).run(20.0, H0=H0).summary()
    bad = bad["energy_balance_residual_J"]

    # 2. with the integrator on: the controller's state is logged as columns
    res_i = Simulator(v, pd_controller(v.mass, k_i=1.0)).run(20.0, H0=H0)
    cols = res_i.columns()
    check("ctrl_ix" in cols, "the controller state is logged")
    ie = [cols[f"ctrl_i{a}"][-1] for a in "xyz"]
    print(f"PD+g with k_i = 1: final ∫e = ({ie[0]:.4f}, {ie[1]:.4f}, {ie[2]:.4f}) m·s")
    want = (0.0088, -0.0052, 0.0035)  # what the README quotes, to its 4 decimals
    check(all(abs(g - w) <= 5e-5 for g, w in zip(ie, want)), "∫e as the README says")
    unseen = res_i.summary()["energy_balance_residual_J"]
    print(f"energy-balance residual, a wrong V (twice k_p): {bad:.2f} J; "
          f"k_i = 1 (power V does not account for): {unseen:.2f} J")  # fmt: skip
    check(abs(bad - 1.14) <= 0.005, "twice the position spring in V: 1.14 J residual")
    check(abs(unseen - 0.25) <= 0.005, "the integrator's unaccounted power: 0.25 J residual")

    # 3. N vehicles, next to the built-in EB-PBC
    ebpbc = EBPBC(K_t=[12, 12, 12], K_o=[0.8, 0.7, 0.5], K_d=[0.3] * 3 + [2.5] * 3, mass=v.mass)
    _, mine = throughput(Simulator(v, pd, n=a.n), a.duration, H0)
    _, builtin = throughput(Simulator(v, ebpbc, n=a.n), a.duration, H0)
    print(f"phuav {phuav.__version__}, N = {a.n}, {a.duration:g} s each")
    print(
        f"compiled controller: {mine:.2f} M vehicle-steps/s; "
        f"built-in EB-PBC: {builtin:.2f} M vehicle-steps/s"
    )


if __name__ == "__main__":
    main()
