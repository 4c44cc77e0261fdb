"""Figures of a run: an overview, and analogues of the paper's Fig. 5 and Fig. 7.

Plotting is a function of the result (``plot_x(result, ...)`` returns the
Figure); ``Result.plot()`` delegates here.  Uses matplotlib's object API, so
it works without a display.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "plot_overview",
    "plot_fig5",
    "plot_fig7",
    "plot_energy",
    "plot_tank",
    "save_figures",
]

_ROTOR_COLORS = [
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
]


def _figure(nrows, height=2.2):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, height * nrows + 0.6), layout="constrained")
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, axes


def _pwm(ax, df, n):
    for k in range(n):
        ax.plot(df["t"], df[f"pwm_{k + 1}"], lw=1.0, color=_ROTOR_COLORS[k % 8], label=f"{k + 1}")
    ax.set_ylabel("Rotor PWM [%]")
    ax.set_ylim(-3, 103)
    ax.legend(ncol=n, fontsize=8, loc="upper right", title="rotor", title_fontsize=8)
    ax.grid(alpha=0.3)


def plot_fig5(result, vehicle: int = 0):
    """Experiment 1 (Fig. 5): measured normal force (top), commanded PWM (bottom)."""
    df = result.to_pandas(vehicle)
    n = result.meta.get("n_rotors", 6)
    fig, (a1, a2) = _figure(2, 2.6)
    a1.plot(df["t"], df["force_measured"], lw=0.8, color="0.6", label="sensor")
    a1.plot(df["t"], df["force_normal"], lw=1.2, color="k", label="contact (true)")
    a1.set_ylabel("Measured normal force [N]")
    a1.legend(fontsize=8, loc="upper left")
    a1.grid(alpha=0.3)
    _pwm(a2, df, n)
    a2.set_xlabel("Time [s]")
    fig.suptitle("Wall push (paper Fig. 5 analogue)")
    return fig


def plot_fig7(result, vehicle: int = 0):
    """Experiment 2 (Fig. 7): commanded PWM, plus roll and position."""
    df = result.to_pandas(vehicle)
    n = result.meta.get("n_rotors", 6)
    fig, (a1, a2, a3) = _figure(3, 2.3)
    _pwm(a1, df, n)
    a2.plot(df["t"], df["roll"], color="k", lw=1.2, label="roll")
    a2.plot(df["t"], df["roll_d"], color="k", lw=0.8, ls="--", label="roll desired")
    a2.set_ylabel("Roll [deg]")
    a2.legend(fontsize=8)
    a2.grid(alpha=0.3)
    for c, col in zip("xyz", ["C0", "C1", "C2"]):
        a3.plot(df["t"], df[f"{c}_cs"], color=col, lw=1.2, label=c)
        a3.plot(df["t"], df[f"{c}_d"], color=col, lw=0.8, ls="--")
    a3.set_ylabel("Position [m]")
    a3.set_xlabel("Time [s]")
    a3.legend(fontsize=8, ncol=3)
    a3.grid(alpha=0.3)
    fig.suptitle("Tilted hover (paper Fig. 7 analogue)")
    return fig


def plot_energy(result, vehicle: int = 0):
    """Energy terms and the closed-loop balance residual."""
    df = result.to_pandas(vehicle)
    fig, (a1, a2) = _figure(2, 2.6)
    if "energy" in df:
        a1.plot(df["t"], df["energy"], lw=1.4, label="H_cl (kinetic + H_p)")
    for name, label in [
        ("E_damp", "∫ Tᵀ K_d T"),
        ("E_mismatch", "∫ Tᵀ ΔW (actuation)"),
        ("E_saturation", "∫ Tᵀ ΔW_c (clipping)"),
        ("V_wall", "wall storage"),
        ("E_contact", "contact dissipation"),
        ("E_wind", "wind work"),
        ("E_ref", "set-point work"),
    ]:
        if np.any(df[name] != 0):
            a1.plot(df["t"], df[name], lw=1.0, label=label)
    a1.set_ylabel("Energy [J]")
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    col = "balance" if "balance" in df else "balance_phys"
    a2.plot(df["t"], df[col], color="k", lw=1.0)
    a2.set_ylabel("Balance residual [J]")
    a2.set_xlabel("Time [s]")
    a2.grid(alpha=0.3)
    fig.suptitle("Energy balance")
    return fig


def plot_overview(result, vehicle: int = 0):
    """Position and attitude against the set-point, thrusts with limits, PWM, energy."""
    df = result.to_pandas(vehicle)
    n = result.meta.get("n_rotors", 6)
    fig, ax = _figure(5, 2.0)
    for c, col in zip("xyz", ["C0", "C1", "C2"]):
        ax[0].plot(df["t"], df[f"{c}_cs"], color=col, lw=1.2, label=c)
        ax[0].plot(df["t"], df[f"{c}_d"], color=col, lw=0.8, ls="--")
    ax[0].set_ylabel("Ψ_CS position [m]")
    ax[0].legend(fontsize=8, ncol=3)
    for c, col in zip(["roll", "pitch", "yaw"], ["C0", "C1", "C2"]):
        ax[1].plot(df["t"], df[c], color=col, lw=1.2, label=c)
        ax[1].plot(df["t"], df[f"{c}_d"], color=col, lw=0.8, ls="--")
    ax[1].set_ylabel("Attitude [deg]")
    ax[1].legend(fontsize=8, ncol=3)
    lo, hi = result.rotor_limits
    ax[2].axhspan(0, float(lo[vehicle].max()), color="0.85", label="below idle")
    ax[2].axhline(float(hi[vehicle].min()), color="0.5", ls=":", lw=1.0, label="max thrust")
    for k in range(n):
        ax[2].plot(df["t"], df[f"lambda_{k + 1}"], lw=1.0, color=_ROTOR_COLORS[k % 8])
    ax[2].set_ylabel("Thrust λ [N]")
    ax[2].legend(fontsize=8, loc="upper right")
    _pwm(ax[3], df, n)
    if "energy" in df:
        ax[4].plot(df["t"], df["energy"], lw=1.2, label="H_cl")
    ax[4].plot(df["t"], df["E_damp"], lw=1.0, label="∫ Tᵀ K_d T")
    ax[4].set_ylabel("Energy [J]")
    ax[4].set_xlabel("Time [s]")
    ax[4].legend(fontsize=8)
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(f"{result.meta.get('scenario_name', 'run')}: {result.reason(vehicle)}")
    return fig


#: The tank's flows as the controller logs them (docs/model.md §3.8): column,
#: label, sign in the tank's ledger (+ fills, − drains).
_TANK_FLOWS = [
    ("ctrl_tank_damp", "filled by damping (40)", +1),
    ("ctrl_tank_ref", "set-point / stiffness moves", -1),
    ("ctrl_tank_sat", "saturation ΔW_cᵀΔq > 0", -1),
    ("ctrl_tank_mismatch", "sampled-data mismatch (TDPO)", -1),
    ("ctrl_tank_spill", "spilled above T_max", -1),
    ("ctrl_tank_unpaid", "unpaid (should stay 0)", +1),
]


def has_tank(result) -> bool:
    return "tank" in result.meta.get("controller_state", ())


def plot_tank(result, vehicle: int = 0):
    """The energy tank (docs/model.md §3.8): contact force and PWM (top), the
    tank's level against its bounds, its cumulative flows with their signs in
    the ledger, and the set-point the controller uses against the commanded one."""
    df = result.to_pandas(vehicle)
    n = result.meta.get("n_rotors", 6)
    fig, (a0, a1, a2, a3) = _figure(4, 2.2)
    if "force_normal" in df and df["force_normal"].abs().max() > 0:
        a0.plot(df["t"], df["force_normal"], lw=1.2, color="k", label="contact force [N]")
        a0.set_ylabel("Normal force [N]")
        a0.legend(fontsize=8, loc="upper left")
        a0.grid(alpha=0.3)
    else:
        _pwm(a0, df, n)
    a1.plot(df["t"], df["ctrl_tank"], lw=1.4, color="#1f77b4", label="tank T")
    sc = result.meta.get("scenario", {}).get("controller", {}).get("tank", {})
    for key, style in (("min", ":"), ("max", "--")):
        if key in sc:
            a1.axhline(sc[key], color="0.4", ls=style, lw=0.9, label=f"T_{key} = {sc[key]:g} J")
    a1.set_ylabel("Tank [J]")
    a1.legend(fontsize=8, loc="upper right")
    a1.grid(alpha=0.3)
    for (col, label, sign), color in zip(_TANK_FLOWS, _ROTOR_COLORS):
        if col in df and df[col].abs().max() > 0:
            a2.plot(df["t"], sign * df[col], lw=1.1, color=color,
                    label=f"{'+' if sign > 0 else '−'} {label}")  # fmt: skip
    a2.set_ylabel("Cumulative flow [J]")
    a2.legend(fontsize=7, loc="upper left", title="sign in the tank's ledger", title_fontsize=7)
    a2.grid(alpha=0.3)
    for j, axis in enumerate("xyz"):
        col = f"ctrl_sp_{9 + j}"
        if df[f"{axis}_d"].std() > 0 or df[col].std() > 0:
            c = _ROTOR_COLORS[j]
            a3.plot(df["t"], df[f"{axis}_d"], lw=1.0, color=c, ls="--", label=f"{axis} commanded")
            a3.plot(df["t"], df[col], lw=1.3, color=c, label=f"{axis} virtual (tank-limited)")
    a3.set_ylabel("Set-point of Ψ_CS [m]")
    a3.legend(fontsize=8, loc="upper left")
    a3.grid(alpha=0.3)
    a3.set_xlabel("Time [s]")
    fig.suptitle(f"{result.meta.get('scenario_name', 'run')}: energy tank")
    return fig


def save_figures(result, directory, kind: str = "overview", vehicle: int = 0) -> list:
    """Write the figures of a run as PNG files; returns their paths."""
    from pathlib import Path

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    figs = {"overview": plot_overview(result, vehicle), "energy": plot_energy(result, vehicle)}
    if kind == "wall-push":
        figs["fig5_force_pwm"] = plot_fig5(result, vehicle)
    if kind == "tilted-hover":
        figs["fig7_pwm_roll"] = plot_fig7(result, vehicle)
    if kind in ("wall-push-stiff", "contact-loss"):
        figs["fig5_force_pwm"] = plot_fig5(result, vehicle)
    if has_tank(result):
        figs["tank"] = plot_tank(result, vehicle)
    paths = []
    for name, fig in figs.items():
        p = d / f"{name}.png"
        fig.savefig(p, dpi=110)
        paths.append(p)
    return paths
