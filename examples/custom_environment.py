"""A user environment: an elastic tether from a ground anchor, via Environment(external=...).

What it shows
    * the external-wrench protocol: any object with ``wrench(t, H_IB, T_B) -> (N, 6)``
      returning a body wrench (τ, f); the simulator evaluates it at the controller
      rate (100 Hz) and holds it in between, and integrates its power into the
      log's ``E_ext`` column;
    * ``Tether``: an elastic rope from an anchor on the ground to a point of the
      body that pulls only when stretched beyond its rest length;
    * a run in which the set-point moves away from the anchor until the rope is
      taut: the EB-PBC's spring and the tether settle where their forces balance,
      which a static force balance predicts;
    * the energy bookkeeping with a user wrench: the work the tether did (``E_ext``,
      negative: it took energy out of the vehicle and stored it in the rope), the
      rope's elastic energy at the end, and the closed-loop balance
      H_cl + V_wall + E_damp + E_contact − E_wind − E_mismatch − E_ext − E_ref = const,
      which closes to integration error.

Output: ``tether.png`` and ``overview.png`` in ``--out`` (default: a new temporary
folder).  Takes about 4 s, plus about 20 s the first time phuav is imported after
an install or ``make clean`` (numba compiling its kernels).

    python examples/custom_environment.py --out out/tether
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from _check import check  # examples/_check.py: an exception, not assert
from scipy.optimize import fsolve

import phuav
from phuav.lie import se3


class Tether:
    """Elastic rope from ``anchor`` (Ψ_I, m) to ``attach`` (Ψ_B, m), slack below ``rest_length``.

    Tension ``k max(|d| − L₀, 0)`` along the rope, ``d`` from the anchor to the
    attachment point; the body wrench is ``f = Rᵀ f_I``, ``τ = attach × f``.
    """

    def __init__(self, anchor, attach, rest_length, stiffness):
        self.anchor = np.asarray(anchor, dtype=float)
        self.attach = np.asarray(attach, dtype=float)
        self.L0 = float(rest_length)
        self.k = float(stiffness)

    def stretch(self, H_IB):
        """Elongation beyond the rest length (m), (N,)."""
        p = H_IB[:, :3, 3] + H_IB[:, :3, :3] @ self.attach
        return np.maximum(np.linalg.norm(p - self.anchor, axis=-1) - self.L0, 0.0)

    def energy(self, H_IB):
        """Elastic energy ½ k stretch² stored in the rope (J), (N,)."""
        return 0.5 * self.k * self.stretch(H_IB) ** 2

    def wrench(self, t, H_IB, T_B):
        R = H_IB[:, :3, :3]
        p = H_IB[:, :3, 3] + R @ self.attach
        d = p - self.anchor
        L = np.linalg.norm(d, axis=-1, keepdims=True)
        f_I = -self.k * np.maximum(L - self.L0, 0.0) * d / np.maximum(L, 1e-12)
        f_B = np.einsum("nji,nj->ni", R, f_I)
        tau = np.cross(self.attach, f_B)
        return np.concatenate([tau, f_B], axis=1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="output folder (default: a temporary folder)")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="phuav-tether-"))
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    veh = phuav.Hexarotor.betax()
    K_t = 12.0
    ctrl = phuav.EBPBC(
        K_t=[K_t] * 3, K_o=[0.9, 0.7, 0.5], K_d=[3.6, 3.5, 2.1, 7.0, 7.0, 7.0], mass=veh.mass
    )
    tether = Tether(anchor=[0.0, 0.0, 0.0], attach=[0.0, 0.0, 0.0], rest_length=1.2, stiffness=15.0)
    # hover 1 m above the anchor (rope slack), then move the set-point away over 5 s
    p_start, p_goal = np.array([0.0, 0.0, 1.0]), np.array([1.2, 0.0, 1.4])
    ref = phuav.Schedule(
        [
            phuav.Keyframe(t=0.0, position=tuple(p_start)),
            phuav.Keyframe(t=2.0, position=tuple(p_start)),
            phuav.Keyframe(t=7.0, position=tuple(p_goal)),
        ]
    )
    sim = phuav.Simulator(
        veh,
        ctrl,
        reference=ref,
        environment=phuav.Environment(external=tether),
        sensing=phuav.Sensing(position_noise=5e-4, gyro_noise=5e-3, latency=0.01),
        seed=0,
    )
    res = sim.run(25.0, H0=se3.make_pose(xi=p_start))
    check(res.ok, res.reason())
    df = res.to_pandas()

    # prediction: K_t (p_goal − p) = k (|p| − L₀) p/|p| (the rope is taut; level attitude)
    def residual(p):
        L = np.linalg.norm(p)
        return K_t * (p_goal - p) - tether.k * (L - tether.L0) * p / L

    p_pred = fsolve(residual, p_goal)
    p_end = res.series["H"][-1, 0, :3, 3]
    H_end = res.series["H"][-1:, 0]
    tension = tether.k * tether.stretch(H_end)[0]
    E_ext = df["E_ext"].to_numpy()

    def fmt(p):
        return "(" + ", ".join(f"{round(float(x), 4) + 0.0:.4f}" for x in p) + ")"

    print(
        f"final position {fmt(p_end)} m; static force balance predicts {fmt(p_pred)} m "
        f"(difference {np.linalg.norm(p_end - p_pred) * 1e3:.2f} mm)"
    )
    print(
        f"tether tension at the end {tension:.3f} N "
        f"(stretch {tether.stretch(H_end)[0] * 100:.2f} cm)"
    )
    print(
        f"work done by the tether on the vehicle, E_ext = {E_ext[-1]:+.4f} J; "
        f"elastic energy in the rope at the end {tether.energy(H_end)[0]:.4f} J"
    )
    print("  (they differ by what the zero-order hold adds: the wrench is held for 10 ms)")
    print(
        f"set-point work E_ref = {df['E_ref'].iloc[-1]:+.4f} J, "
        f"damping E_damp = {df['E_damp'].iloc[-1]:.4f} J, "
        f"actuation mismatch E_mismatch = {df['E_mismatch'].iloc[-1]:+.4f} J"
    )
    bal = float(np.max(np.abs(df["balance"])))
    bal_phys = float(np.max(np.abs(df["balance_phys"])))
    print(
        f"closed-loop energy balance residual max |balance| = {bal:.1e} J, "
        f"physical max |balance_phys| = {bal_phys:.1e} J"
    )
    # observed: 4.5e-9 J for both balances, 0.04 mm from the prediction
    check(bal < 5e-8 and bal_phys < 5e-8, "the energy balances close")
    check(np.linalg.norm(p_end - p_pred) < 2e-4, "the static force balance predicts the end")

    from matplotlib.figure import Figure

    stretch = tether.stretch(res.series["H"][:, 0])
    fig = Figure(figsize=(8.0, 5.0), layout="constrained")
    a1, a2 = fig.subplots(2, 1, sharex=True)
    a1.plot(df["t"], tether.k * stretch, color="k", label="tension [N]")
    for c, col in (("x", "C0"), ("z", "C2")):
        a1.plot(df["t"], df[c], color=col, label=f"{c} [m]")
        a1.plot(df["t"], df[f"{c}_d"], color=col, ls="--", lw=0.8, label=f"{c}_d [m]")
    a1.legend(fontsize=8, ncol=3)
    a2.plot(df["t"], E_ext, label="E_ext (tether work)")
    a2.plot(df["t"], -tether.energy(res.series["H"][:, 0]), ls="--", label="−½ k stretch²")
    a2.plot(df["t"], df["E_ref"], label="E_ref (set-point work)")
    a2.plot(df["t"], df["energy"], label="H_cl")
    a2.set_ylabel("energy [J]")
    a2.set_xlabel("time [s]")
    a2.legend(fontsize=8)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.savefig(out / "tether.png", dpi=100)
    res.plot().savefig(out / "overview.png", dpi=100)
    print(
        f"wrote {out / 'tether.png'} and {out / 'overview.png'} "
        f"({time.perf_counter() - t_start:.1f} s)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
