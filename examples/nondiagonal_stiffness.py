"""Non-diagonal stiffness: an EB-PBC whose springs have rotated principal axes.

What it shows
    * an :class:`phuav.EBPBC` with non-diagonal K_t and K_o, built from principal
      stiffnesses and principal axes (35), whose orientational co-stiffnesses
      G_o = ½ tr(K_o) I − K_o (34) are distinct, so Assumption 1 holds (no warning);
    * the four free-flight equilibria (50) with the eigenvalues of their
      linearised stiffness K*_i (52), checked against finite differences of the
      implemented law, and which of them are stable (only R* = I, K* = K_s (53));
    * that the law is unchanged when the inertial frame is moved (Remark 2);
    * a free-flight regulation with the :class:`phuav.Simulator` and ideal
      actuation (``ideal=True``): H_cl never rises (51) and the energy balance
      closes;
    * the tip impedance (55) with the centre of stiffness at the end-effector:
      I_E, K^E_d, K_s and the modes of I_E δT̈ + K^E_d δṪ + K_s δT = 0.

Output: ``energy.png`` and ``overview.png`` in ``--out`` (default: a new temporary
folder).  Takes about 4 s, plus about 20 s the first time phuav is imported after
an install or ``make clean`` (numba compiling its kernels).

    python examples/nondiagonal_stiffness.py --out out/nondiagonal
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from _check import check  # examples/_check.py: an exception, not assert

import phuav
from phuav.app.plotting import plot_energy
from phuav.control.analysis import (
    equilibria,
    impedance_modes,
    numerical_stiffness,
    tip_impedance,
)
from phuav.lie import se3

np.set_printoptions(precision=4, suppress=True, linewidth=100)


def spd(principal, axes_rpy_deg):
    """Symmetric matrix R_x diag(principal) R_xᵀ, R_x from ZYX angles in degrees (35)."""
    R_x = se3.rpy_to_R(*np.radians(axes_rpy_deg))
    return R_x @ np.diag(principal) @ R_x.T


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="output folder (default: a temporary folder)")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="phuav-nondiagonal-"))
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    veh = phuav.Hexarotor.betax()
    K_t = spd([8.0, 12.0, 16.0], [20.0, -10.0, 35.0])  # N/m
    K_o = spd([0.5, 0.8, 1.1], [10.0, 25.0, -30.0])  # N m/rad
    K_d = np.diag([3.6, 3.5, 2.1, 7.0, 7.0, 7.0])  # the paper's damping
    with warnings.catch_warnings():
        warnings.simplefilter("error", phuav.AssumptionWarning)  # Assumption 1 must hold
        ctrl = phuav.EBPBC(K_t=K_t, K_o=K_o, K_d=K_d, mass=veh.mass)

    print("K_t [N/m] =\n", K_t)
    print("K_o [N m/rad] =\n", K_o)
    lam, gam, R_x = phuav.principal_axes(K_o)
    print(f"principal stiffnesses of K_o  Λ_o = {lam}")
    print(f"principal co-stiffnesses      Γ_o = {gam}  (distinct: Assumption 1 holds)")
    print("principal axes R_x (columns e_o1, e_o2, e_o3) =\n", R_x)

    # ---------------------------------------------------------- equilibria (50)-(53)
    print("\nFree-flight equilibria (50), ξ* = 0, P* = 0:")
    for e in equilibria(ctrl):
        K_fd = numerical_stiffness(ctrl, e.H_D_CS)  # −∂W/∂δX of the implemented law
        err = np.max(np.abs(K_fd - e.K_star))
        verdict = "stable (K* > 0)" if e.stable else "unstable (K* indefinite)"
        print(f"  {e.label:22s} eig K* = {e.eigenvalues}  {verdict}; |K* − FD| = {err:.1e}")
        check(err < 1e-9, f"{e.label}: (52) agrees with finite differences")  # seen ≤ 7e-11

    # ---------------------------------------------------------- Remark 2
    rng = np.random.default_rng(0)
    H_IB = se3.exp(rng.normal(size=6))
    H_ID = se3.exp(rng.normal(size=6))
    T_B = rng.normal(size=6)
    H_move = se3.make_pose(se3.rot_z(0.7), [3.0, -2.0, 1.0])  # keeps ẑ_I: gravity allows it
    dW = ctrl.wrench(H_move @ H_IB, T_B, H_move @ H_ID) - ctrl.wrench(H_IB, T_B, H_ID)
    print(f"\nRemark 2: moving Ψ_I changes the wrench by {np.max(np.abs(dW)):.1e} N (invariant)")
    check(np.max(np.abs(dW)) < 1e-12, "the wrench is frame invariant (Remark 2)")  # seen 9e-15

    # ---------------------------------------------------------- regulation (ideal)
    H_D = se3.make_pose(se3.rpy_to_R(*np.radians([10.0, -5.0, 30.0])), [1.0, 0.5, 2.0])
    H0 = se3.make_pose(se3.rpy_to_R(*np.radians([40.0, -30.0, 150.0])), [0.0, -0.5, 1.0])
    T0 = np.array([0.3, -0.2, 0.5, 0.4, 0.0, -0.3])
    sim = phuav.Simulator(veh, ctrl, reference=H_D, ideal=True)
    res = sim.run(30.0, H0=H0, T0=T0)
    df = res.to_pandas()
    s = res.summary()
    rise = float(np.max(np.diff(df["energy"].to_numpy())))
    print(f"\nRegulation, ideal actuation: {s['reason']}")
    print(
        f"  H_cl: {df['energy'].iloc[0]:.3f} J → {df['energy'].iloc[-1]:.2e} J, "
        f"largest rise per tick {rise:.1e} J (51: never rises)"
    )
    print(
        f"  final position error {s['final_position_error_m']:.1e} m, "
        f"settling time {s['settling_time_s']:.2f} s, "
        f"energy-balance residual {s['energy_balance_residual_J']:.1e} J"
    )
    check(rise <= 0.0, "H_cl never rises (51)")  # seen −1.5e-8 J: it falls every tick
    check(s["final_position_error_m"] < 1e-9, "it converges")  # seen 3e-14 m
    check(abs(s["energy_balance_residual_J"]) < 1e-8, "the balance closes")  # seen 4.5e-10 J

    # ---------------------------------------------------------- impedance (55)
    ctrl_tip = ctrl.with_center_of_stiffness(veh.H_B_CS_tip)  # Ψ_CS = Ψ_E
    I_E, K_d_E, K_s = tip_impedance(ctrl_tip, veh.inertia)
    modes = impedance_modes(I_E, K_d_E, K_s)
    check(np.all(modes.real < 0.0), "every impedance mode is damped")
    print(f"\nTip impedance (55) at ξ^B_E = {veh.H_B_E[:3, 3]} m (rotational block first):")
    print("  I_E =\n", I_E)
    print("  K^E_d =\n", K_d_E)
    print("  K_s = blockdiag(K_o, K_t) =\n", K_s)
    print(f"  modes s of (55), {len(modes)} of them, all in the left half-plane:")
    for z in modes[modes.imag >= 0]:
        if abs(z.imag) < 1e-9:
            print(f"    s = {z.real:+9.3f}           real: time constant {-1.0 / z.real:6.3f} s")
        else:
            wn = abs(z)
            zeta = -z.real / wn
            print(f"    s = {z.real:+9.3f} ± {z.imag:6.3f}j  ω_n = {wn:6.3f} rad/s, ζ = {zeta:.3f}")

    fig = plot_energy(res)
    fig.savefig(out / "energy.png", dpi=100)
    res.plot().savefig(out / "overview.png", dpi=100)
    print(
        f"\nwrote {out / 'energy.png'} and {out / 'overview.png'} "
        f"({time.perf_counter() - t_start:.1f} s)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
