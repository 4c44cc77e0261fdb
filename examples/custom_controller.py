"""A user controller plugged into phuav.Simulator, compared with the EB-PBC.

What it shows
    * the controller protocol: any object with ``wrench(H_IB, T_B, H_ID) -> (N, 6)``
      returning the desired body wrench (τ, f) for a batch of N vehicles; the
      simulator then allocates it to the rotors, clips it to their thrust limits,
      holds it for one 10 ms controller tick and runs the motors' lag;
    * ``LogPD``, a hand-written PD with gravity compensation: the attitude error
      is the rotation vector log(R_Dᵀ R) in the body frame, the position error is
      expressed in the inertial frame Ψ_I;
    * the same start and set-point flown by ``LogPD``, by phuav's own split
      baseline ``phuav.control.splitpd.SplitPD`` and by the paper's EB-PBC, all with the
      paper's stiffness and damping numbers and the same realistic actuation and
      sensing noise; settling time, errors and time at the rotor limits printed;
    * the physical energy balance ``balance_phys`` (H − ∫ rotor work − …), which
      the log keeps for any controller; the closed-loop ``balance`` needs a
      compiled controller that declares its potential and dissipation (see
      examples/compiled_controller.py).

Output: ``compare.png`` (position and attitude error of the three runs) in ``--out``
(default: a new temporary folder).  Takes about 4 s, plus about 20 s the first time
phuav is imported after an install or ``make clean`` (numba compiling its kernels).

    python examples/custom_controller.py --out out/custom-controller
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
from phuav.control.splitpd import SplitPD
from phuav.lie import se3

G = 9.81


class LogPD:
    """PD on the rotation vector and on the inertial position, plus gravity compensation.

    ``f_I = −k_p (ξ − ξ_D) − k_v ξ̇ + m g ẑ``, ``f = Rᵀ f_I``,
    ``τ = −K_R log(R_Dᵀ R)∨ − K_ω ω``, with ``R = R^I_B``, body twist ``(ω, v)``.
    Gains are diagonals (length 3).
    """

    def __init__(self, *, k_p, k_v, K_R, K_omega, mass, g=G):
        self.k_p = np.asarray(k_p, dtype=float)
        self.k_v = np.asarray(k_v, dtype=float)
        self.K_R = np.asarray(K_R, dtype=float)
        self.K_omega = np.asarray(K_omega, dtype=float)
        self.mg = mass * g

    def wrench(self, H_IB, T_B, H_ID):
        """(N, 4, 4), (N, 6), (N, 4, 4) → (N, 6) body wrench (τ, f) in N·m and N."""
        R, xi = H_IB[:, :3, :3], H_IB[:, :3, 3]
        R_D, xi_D = H_ID[:, :3, :3], H_ID[:, :3, 3]
        w, v = T_B[:, :3], T_B[:, 3:]
        xi_dot = np.einsum("nij,nj->ni", R, v)  # inertial velocity of the CoM
        f_I = -self.k_p * (xi - xi_D) - self.k_v * xi_dot
        f_I[:, 2] += self.mg  # hover: the rotors carry the weight (g points up, docs/model.md §1)
        f_B = np.einsum("nji,nj->ni", R, f_I)  # Rᵀ f_I
        e_R = se3.so3_log(np.swapaxes(R_D, -1, -2) @ R)
        tau = -self.K_R * e_R - self.K_omega * w
        return np.concatenate([tau, f_B], axis=1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="output folder (default: a temporary folder)")
    ap.add_argument("--duration", type=float, default=25.0, help="simulated seconds")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="phuav-controller-"))
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    veh = phuav.Hexarotor.betax()
    # the paper's numbers (Section VII), used by all three controllers
    k_p, k_v = [12.0] * 3, [7.0] * 3
    K_R, K_omega = [0.8, 0.8, 0.5], [3.6, 3.5, 2.1]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", phuav.AssumptionWarning)  # the paper's K_o
        ebpbc = phuav.EBPBC(K_t=k_p, K_o=K_R, K_d=K_omega + k_v, mass=veh.mass)
    controllers = {
        "LogPD (this file)": LogPD(k_p=k_p, k_v=k_v, K_R=K_R, K_omega=K_omega, mass=veh.mass),
        "SplitPD (phuav.control.splitpd)": SplitPD(
            K_p=k_p, K_v=k_v, K_R=K_R, K_omega=K_omega, mass=veh.mass
        ),
        "EBPBC (the paper)": ebpbc,
    }

    # the start of the built-in free-flight scenario: ~1 m away, 90° of yaw error
    H0 = se3.make_pose(se3.rpy_to_R(*np.radians([20.0, 20.0, 90.0])), [0.6, -0.6, -0.5])
    H_D = np.eye(4)
    sensing = phuav.Sensing(
        position_noise=5e-4,
        attitude_noise=1.7e-3,
        gyro_noise=5e-3,
        velocity_noise=1e-2,
        latency=0.01,
    )
    results = {}
    print(
        f"{'controller':26s} {'settle [s]':>10s} {'max|Δξ| [m]':>11s} "
        f"{'final|Δξ| [m]':>13s} {'max|Δθ| [deg]':>13s} {'at limits [s]':>13s} "
        f"{'balance_phys [J]':>16s}"
    )
    for name, ctrl in controllers.items():
        sim = phuav.Simulator(veh, ctrl, reference=H_D, sensing=sensing, seed=0)
        res = sim.run(args.duration, H0=H0)
        results[name] = res
        s = res.summary()
        bal = float(np.max(np.abs(res.series["balance_phys"])))
        settle = s["settling_time_s"]
        print(
            f"{name:26s} {settle:10.2f} {s['max_position_error_m']:11.3f} "
            f"{s['final_position_error_m']:13.4f} {s['max_attitude_error_deg']:13.1f} "
            f"{sum(s['time_saturated_s']):13.2f} {bal:16.1e}"
        )
        check(res.ok, f"{name}: {res.reason()}")
        # observed ~6e-9 J (integration error of RKMK4 at 1 ms)
        check(bal < 1e-7, f"{name}: the physical energy balance does not close ({bal} J)")
        check(s["final_position_error_m"] < 0.01, f"{name}: it reaches the set-point")
    print("settling: position within 5 cm and attitude within 2 deg from then on")

    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 5.0), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for name, res in results.items():
        H = res.series["H"][:, 0]
        HD = res.series["HID"][:, 0]
        e_pos = np.linalg.norm(H[:, :3, 3] - HD[:, :3, 3], axis=-1)
        R_err = np.swapaxes(HD[:, :3, :3], -1, -2) @ H[:, :3, :3]
        e_att = np.degrees(np.linalg.norm(se3.so3_log(R_err), axis=-1))
        ax1.plot(res.t, e_pos, label=name)
        ax2.plot(res.t, e_att, label=name)
    ax1.set_ylabel("position error [m]")
    ax2.set_ylabel("attitude error [deg]")
    ax2.set_xlabel("time [s]")
    ax1.legend(fontsize=8)
    for a in (ax1, ax2):
        a.grid(alpha=0.3)
    fig.savefig(out / "compare.png", dpi=100)
    print(f"wrote {out / 'compare.png'} ({time.perf_counter() - t_start:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
