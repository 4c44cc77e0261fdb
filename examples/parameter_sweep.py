"""A small parameter sweep in plain Python: the wall push for several stiffnesses K_t.

What it shows
    * ``phuav.scenario(name, overrides, **fields)`` + ``phuav.simulate(...)`` in a
      loop: the built-in ``wall-push`` shortened as in the test suite (approach
      the wall in 6 s, then move the desired tip position 0.85 m into it at
      5 cm/s, hold from t = 25 s to 40 s), once per translational stiffness
      K_t = k I;
    * per gain: the force the spring demands (k · 0.85 m), the largest and the
      held contact force, when the force settled, which rotors sat at their
      lower limit, and whether the vehicle kept its attitude;
    * what the paper's Remark 3 does and does not cover.  Below the static push
      limit (9.6 N, ``phuav limits``) the force is the spring's.  The paper's
      K_t = 12 N/m demands 10.2 N, a little above it: the rotors saturate and the
      force plateaus at the limit, stably.  A stiffer spring demands much more
      than the rotors can give; the clipped allocation then produces a wrench
      error ΔW_c ≠ 0 whose work (``E_mismatch``) the passivity argument does not
      bound: in this model the vehicle yaws, rolls and slides along the wall, is
      thrown off it and is lost (at 15 N/m already).

For many runs, perturbed parameters or a cluster use ``phuav sweep`` instead.

Output: ``sweep.png`` (contact force against time for each gain) and ``sweep.csv``
(one row per gain) in ``--out`` (default: a new temporary folder).  Takes about
5 s (under 1 s per gain), plus about 20 s the first time phuav is imported after an
install or ``make clean`` (numba compiling its kernels).

    python examples/parameter_sweep.py --out out/kt-sweep
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from _check import check  # examples/_check.py: an exception, not assert

import phuav
from phuav.control import limits

GAINS = (6.0, 9.0, 12.0, 15.0, 24.0)  # N/m
DEPTH = 0.85  # m, desired tip position past the wall at the end of the ramp
T_RAMP_END, T_HOLD, DURATION = 25.0, 28.0, 40.0
# the shortened timeline of tests/test_experiments.py::short_wall_push
KEYFRAMES = [
    {"t": 0.0, "position": [0.5, 0.0, 1.5]},
    {"t": 6.0, "position": [1.0, 0.0, 1.5]},  # tip reaches the wall (x = 1 m)
    {"t": 8.0, "position": [1.0, 0.0, 1.5]},
    {"t": T_RAMP_END, "position": [1.0 + DEPTH, 0.0, 1.5]},
]


def force_settling_time(t, f, t_from, band=0.02, window=0.5):
    """First time ≥ t_from after which f, averaged over ``window`` s, stays within
    ±band of its final value (s)."""
    n = max(1, int(round(window / (t[1] - t[0]))))
    f = np.convolve(f, np.ones(n) / n, mode="same")
    f_end = float(np.mean(f[(t >= t[-1] - 5.0) & (t <= t[-1] - window)]))
    valid = (t >= t_from) & (t <= t[-1] - window)  # away from the averaging's edges
    outside = (np.abs(f - f_end) > band * max(abs(f_end), 1.0)) & valid
    if not outside.any():
        return t_from
    last = int(np.nonzero(outside)[0][-1])
    return float(t[last + 1]) if valid[last + 1] else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="output folder (default: a temporary folder)")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="phuav-sweep-"))
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    limit = limits.max_push_force(phuav.Hexarotor.betax())
    print(f"static push limit of the betaX: {limit.value:.2f} N ({limit.describe()})")
    rows, logs = [], {}
    for k in GAINS:
        sc = phuav.scenario(
            "wall-push",
            {"reference.keyframes": KEYFRAMES, "controller.K_t": [k, k, k]},
            duration=DURATION,
        )
        res = phuav.simulate(sc, quiet_warnings=True)  # the paper's K_o warns (Assumption 1)
        df = res.to_pandas()
        logs[k] = df
        t, f = df["t"].to_numpy(), df["force_normal"].to_numpy()
        hold = t >= T_HOLD
        tilts = np.abs(df[["roll", "pitch"]].to_numpy()).max(axis=1)
        tilt = float(tilts.max())
        i_lost = int(np.argmax(tilts > 45.0)) if tilt > 45.0 else len(t) - 1
        kept = res.ok and tilt < 45.0
        if not res.ok:
            outcome = f"lost: diverged at t = {res.fail_time[0]:.1f} s"
        elif not kept:
            outcome = "lost: turned over"
        else:
            outcome = "holds"
        rows.append(
            {
                "K_t [N/m]": k,
                "demanded [N]": k * DEPTH,
                "max F [N]": float(f.max()) if kept else np.nan,
                "held F [N]": float(f[hold].mean()) if kept else np.nan,
                "F settled [s]": force_settling_time(t, f, 8.0) if kept else np.nan,
                "rotors at idle": ",".join(
                    str(r) for r in range(1, 7) if df[f"sat_low_{r}"][hold].mean() > 0.5
                )
                if kept
                else "-",
                "max tilt [deg]": tilt,
                "E_mismatch [J]": float(df["E_mismatch"].to_numpy()[i_lost]),
                "outcome": outcome,
            }
        )
    table = pd.DataFrame(rows)
    print(table.to_string(index=False, float_format=lambda x: f"{x:.2f}"))
    table.to_csv(out / "sweep.csv", index=False)
    print("F settled: the contact force (0.5 s mean) stays within 2 % of its final value (the")
    print("set-point stops at t = 25 s); max tilt: largest |roll| or |pitch|; E_mismatch: work")
    print("of ΔW_c, the wrench the rotors failed to produce (Remark 3), at the end or when the")
    print("tilt first passed 45°")

    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 4.5), layout="constrained")
    ax = fig.subplots()
    for k, df in logs.items():
        ax.plot(df["t"], df["force_normal"].clip(upper=30.0), lw=1.0, label=f"K_t = {k:g} N/m")
    ax.axhline(limit.value, color="k", ls=":", lw=1.0, label="static push limit")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("normal contact force [N] (clipped at 30 N)")
    ax.set_title("Shortened wall push: contact force for each translational stiffness")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.savefig(out / "sweep.png", dpi=100)
    print(
        f"wrote {out / 'sweep.png'} and {out / 'sweep.csv'} ({time.perf_counter() - t_start:.1f} s)"
    )
    paper = table[table["K_t [N/m]"] == 12.0].iloc[0]
    check(paper["outcome"] == "holds", "the paper's gain holds the wall")
    # the README: "stable at K_t = 12 N/m (10.2 N demanded) and lost at 15 N/m (12.75 N)"
    stiff = table[table["K_t [N/m]"] == 15.0].iloc[0]
    check(stiff["outcome"].startswith("lost") and abs(stiff["demanded [N]"] - 12.75) < 1e-9,
          "K_t = 15 N/m (12.75 N demanded) loses the wall")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
