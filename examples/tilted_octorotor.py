"""A custom vehicle: an octorotor with eight tilted rotors, built from phuav.Rotor.

What it shows
    * a rotor layout of your own: eight :class:`phuav.Rotor` on a 0.4 m circle,
      each thrust axis tilted by ±35° about its arm (alternating), spins
      alternating, assembled into a :class:`phuav.Multirotor` with an
      end-effector 0.6 m ahead of the CoM;
    * its allocation matrix M of (12) (6 × 8), its rank (6: fully actuated;
      ``Multirotor`` refuses a layout of lower rank) and singular values;
    * its static actuator limits from :mod:`phuav.control.limits`, whose functions take
      any multirotor (for more than six rotors they use the minimum-norm
      allocation λ = M⁺ W that the simulator also uses);
    * a short flight with the EB-PBC: move 1 m while rolling to 12° and pitching
      to −8°, with realistic actuation (M⁺ W clipped to the thrust limits,
      motor lag, 100 Hz) and mocap noise; then its summary and the energy balance.

Output: ``overview.png`` in ``--out`` (default: a new temporary folder).  Takes
about 3 s, plus about 20 s the first time phuav is imported after an install or
``make clean`` (numba compiling its kernels; eight rotors need no new compilation).

    python examples/tilted_octorotor.py --out out/octorotor
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from _check import check  # examples/_check.py: an exception, not assert

import phuav
from phuav import se3
from phuav.control import limits

np.set_printoptions(precision=3, suppress=True, linewidth=110)


def octorotor(tilt_deg=35.0, arm=0.4, idle_thrust=0.35) -> phuav.Multirotor:
    """Eight rotors at ψ_k = kπ/4, axis Rz(ψ_k) Rx(±tilt) ẑ, spin (−1)^(k+1)."""
    rotors = []
    for k in range(8):
        Rz = se3.rot_z(k * np.pi / 4.0)
        position = Rz @ np.array([arm, 0.0, 0.0])
        axis = Rz @ se3.rot_x((-1) ** k * np.radians(tilt_deg)) @ np.array([0.0, 0.0, 1.0])
        rotors.append(
            phuav.Rotor(
                position=tuple(position),
                axis=tuple(axis),
                spin=(-1) ** (k + 1),
                drag_ratio=0.0135,  # m, γ
                k_f=2.031e-5,  # N/(rad/s)^2 (betaX's motors: 17.19 N each at 920 rad/s)
                omega_max=920.0,
                thrust_min=idle_thrust,  # N, an armed motor idles
                tau_m=0.0182,  # s
            )
        )
    return phuav.Multirotor(
        tuple(rotors),
        mass=2.4,
        J=np.diag([0.08, 0.08, 0.15]),
        H_B_E=se3.make_pose(xi=[0.6, 0.0, 0.0]),
        name="tilted octorotor",
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="output folder (default: a temporary folder)")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="phuav-octorotor-"))
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    veh = octorotor()
    M = veh.allocation_matrix
    print(f"{veh.name}: {veh.n_rotors} rotors, m = {veh.mass} kg")
    print("allocation matrix M (rows τx τy τz fx fy fz, one column per rotor):\n", M)
    print(
        f"rank M = {np.linalg.matrix_rank(M)} (6: fully actuated); "
        f"singular values {np.linalg.svd(M, compute_uv=False)}"
    )

    print()
    print(limits.format_report(veh))
    print("  (the last line quotes the paper's betaX, for comparison)")
    for name, lim in limits.body_force_limits(veh).items():
        print(f"  extra body force along {name}: {lim.value:6.2f} N ({lim.describe()})")
    m = limits.force_set_metrics(veh)
    print(
        f"  largest zero-torque force ball about hover: radius {m['force_radius']:.2f} N; "
        f"force-set volume {m['force_volume']:.0f} N^3"
    )
    print(
        f"  feasible wrench set: zonotope with {len(limits.feasible_wrench_vertices(veh))} "
        "corner points (2^8)"
    )

    roll, pitch = 12.0, -8.0
    lam = limits.hover_thrusts(veh, np.radians(roll), np.radians(pitch))
    print(
        f"  static hover at roll {roll}°, pitch {pitch}°: thrusts {lam} N, "
        f"margin {float(limits.thrust_margin(veh, lam)):.2f} N"
    )

    ctrl = phuav.EBPBC(
        K_t=[12.0, 12.0, 12.0],
        K_o=[2.4, 2.0, 1.2],
        K_d=[4.5, 4.5, 3.0, 9.0, 9.0, 9.0],
        mass=veh.mass,
    )
    ref = phuav.Schedule(
        [
            phuav.Keyframe(t=0.0, position=(0.0, 0.0, 1.0)),
            phuav.Keyframe(t=2.0, position=(0.0, 0.0, 1.0)),
            phuav.Keyframe(t=6.0, position=(1.0, 0.0, 1.3), rpy_deg=(roll, pitch, 0.0)),
        ]
    )
    sim = phuav.Simulator(
        veh,
        ctrl,
        reference=ref,
        sensing=phuav.Sensing(position_noise=5e-4, attitude_noise=1.7e-3, gyro_noise=5e-3),
        seed=0,
    )
    res = sim.run(20.0, H0=se3.make_pose(xi=[0.0, 0.0, 1.0]))
    s = res.summary()
    df = res.to_pandas()
    print(f"\nflight: {s['reason']}")
    print(
        f"  final position error {s['final_position_error_m'] * 1e3:.1f} mm, "
        f"final roll/pitch {df['roll'].iloc[-1]:.2f}° / {df['pitch'].iloc[-1]:.2f}°"
    )
    print(
        f"  settling time {s['settling_time_s']:.2f} s (5 cm, 2° from then on; the set-point "
        f"moves until t = 6 s)"
    )
    print(
        "  time at a thrust limit per rotor [s]: "
        + ", ".join(f"{x:.2f}" for x in s["time_saturated_s"])
    )
    print(f"  final thrusts {np.round(res.series['lam'][-1, 0], 3)} N")
    print(f"  energy-balance residual {s['energy_balance_residual_J']:.1e} J")
    check(res.ok and s["final_position_error_m"] < 0.002, "it holds the set-point")  # seen 0.4 mm
    check(abs(s["energy_balance_residual_J"]) < 1e-8, "the balance closes")  # seen 1.2e-9 J

    res.plot().savefig(out / "overview.png", dpi=100)
    print(f"wrote {out / 'overview.png'} ({time.perf_counter() - t_start:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
