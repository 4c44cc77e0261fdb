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


#: One marker per rotor, drawn sparsely and staggered along each trace: rotors
#: whose traces coincide (a symmetric pair, or four rotors in one band) stay
#: told apart by their markers.
_ROTOR_MARKERS = "o^sDvP*X"


def _figure(nrows, height=2.2):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, height * nrows + 0.6), layout="constrained")
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, axes


def _title(result, what: str) -> str:
    """'NAME (ideal|realistic): what' — every figure says which run it shows."""
    m = result.meta
    kind = "ideal" if m.get("ideal") else "realistic"
    return f"{m.get('scenario_name', 'run')} ({kind}): {what}"


def _rotor_traces(ax, df, prefix, n, marks: int = 14):
    """One trace per rotor in its colour, rotors above n/2 thinner and drawn
    on top, and each rotor's own marker every ``len/marks`` samples (staggered
    by rotor) drawn above all the traces.  Returns the legend handles."""
    from matplotlib.lines import Line2D

    t = df["t"].to_numpy()
    step = max(1, len(t) // marks)
    handles = []
    for k in range(n):
        color, marker = _ROTOR_COLORS[k % 8], _ROTOR_MARKERS[k % 8]
        lw = 0.8 if k >= (n + 1) // 2 else 1.4
        y = df[f"{prefix}_{k + 1}"].to_numpy()
        ax.plot(t, y, color=color, lw=lw, zorder=2 + 0.1 * k)
        at = slice(step * k // n, None, step)
        ax.plot(t[at], y[at], ls="none", marker=marker, ms=5.0, mfc="white", mew=1.2,
                color=color, zorder=3 + 0.1 * k)  # fmt: skip
        handles.append(Line2D([], [], color=color, lw=lw, marker=marker, ms=5.0, mfc="white",
                              mew=1.2, label=f"{k + 1}"))  # fmt: skip
    return handles


def _rotor_legend(ax, handles, extra=()):
    ax.legend(handles=[*handles, *extra], ncol=len(handles) + len(extra), fontsize=8,
              loc="upper right", title="rotor", title_fontsize=8)  # fmt: skip


def _pwm(ax, df, n):
    handles = _rotor_traces(ax, df, "pwm", n)
    ax.set_ylabel("Rotor PWM [%]")
    ax.set_ylim(-3, 103)
    _rotor_legend(ax, handles)
    ax.grid(alpha=0.3)


def _static(limit, sc):
    """A static limit of the scenario's vehicle, or None when it has none (a
    vehicle that cannot hover statically): the figure is drawn without it."""
    from phuav.app.schema import build_vehicle

    try:
        return limit(build_vehicle(sc))
    except ValueError:
        return None


def scenario_of(result):
    """The run's validated scenario, or None (a Result built in Python)."""
    sc = result.meta.get("scenario")
    if not sc:
        return None
    from phuav.app.schema import Scenario

    return Scenario.model_validate(sc)


def _last_move(result):
    """Time (s) at which the set-point comes to rest for good, or None."""
    sc = scenario_of(result)
    if sc is None or len(sc.reference.keyframes) < 2:
        return None
    k = sc.reference.keyframes
    for a, b in zip(k[-2::-1], k[::-1]):  # from the end: the last segment that moves
        if a.position != b.position or a.rpy_deg != b.rpy_deg or (b.K_t, b.K_o) != (None, None):
            return float(b.t)
    return None


def _intervals(t, on, gap: float):
    """Intervals [a, b] of t where ``on`` holds, merging gaps shorter than ``gap`` s."""
    out = []
    idx = np.flatnonzero(on)
    if idx.size == 0:
        return out
    a = b = t[idx[0]]
    for i in idx[1:]:
        if t[i] - b > gap:
            out.append((a, b))
            a = t[i]
        b = t[i]
    out.append((a, b))
    return out


def _vmark(axes, t, label, ls="--"):
    """A vertical line on every panel; the first panel's legend names it."""
    for j, a in enumerate(axes):
        a.axvline(t, color="0.35", ls=ls, lw=0.9, zorder=1, label=label if j == 0 else None)


def _idle_strip(ax, df, n):
    """One row per rotor, a bar wherever it sits at its idle (lower) thrust limit."""
    t = df["t"].to_numpy()
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    for k in range(n):
        col = f"sat_low_{k + 1}"
        if col not in df:
            continue
        bars = [(a, b - a + dt) for a, b in _intervals(t, df[col].to_numpy() > 0.5, 1.5 * dt)]
        ax.broken_barh(bars, (k + 0.6, 0.8), color=_ROTOR_COLORS[k % 8])
    ax.set_ylim(n + 0.5, 0.5)
    ax.set_yticks(range(1, n + 1))
    ax.tick_params(axis="y", labelsize=7)
    ax.set_ylabel("At idle\n(rotor)")
    ax.grid(alpha=0.3, axis="x")


def _strip_figure(heights):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, sum(heights) + 0.6), layout="constrained")
    axes = fig.subplots(len(heights), 1, sharex=True, gridspec_kw={"height_ratios": heights})
    return fig, axes


def plot_fig5(result, vehicle: int = 0):
    """Experiment 1 (Fig. 5): measured normal force (top, with the wrench
    observer's estimate when the run has one), commanded PWM (bottom).

    Marked: the static push limit of the run's vehicle (:func:`phuav.control.
    limits.max_push_force`), when the first rotor reaches idle, the end of the
    set-point ramp; a strip shows which rotor sits at idle when."""
    df = result.to_pandas(vehicle)
    n = result.meta.get("n_rotors", 6)
    fig, (a1, a2, a3) = _strip_figure([2.6, 2.6, 0.8])
    # the sensor (wide, underneath) and the true force (thin, on top): both visible
    a1.plot(df["t"], df["force_measured"], lw=3.0, color="#6baed6", label="F/T sensor (measured)")
    sc = scenario_of(result)
    if "W_est" in result.series and sc is not None and sc.environment.wall is not None:
        from phuav.sim.results import observer_normal_force

        Fn_hat = observer_normal_force(result, sc.environment.wall.normal, vehicle)
        a1.plot(df["t"], Fn_hat, lw=1.2, color="tab:olive", alpha=0.9,
                label="momentum observer (no sensor)")  # fmt: skip
    a1.plot(df["t"], df["force_normal"], lw=0.7, color="k", label="contact force (true)")
    a1.set_ylabel("Normal force [N]")
    lim = None
    if sc is not None:
        from phuav.control.limits import max_push_force

        lim = _static(max_push_force, sc)
    if lim is not None:
        from phuav.app.paper import describe_binding

        a1.axhline(lim.value, color="tab:red", ls=":", lw=1.1,
                   label=f"static limit {lim.value:.2f} N ({describe_binding(lim)})")  # fmt: skip
    _pwm(a2, df, n)
    _idle_strip(a3, df, n)
    a3.set_xlabel("Time [s]")
    sat = [df["t"][df[f"sat_low_{k + 1}"] > 0.5] for k in range(n) if f"sat_low_{k + 1}" in df]
    first = [float(s.iloc[0]) for s in sat if len(s)]
    if first:
        _vmark((a1, a2, a3), min(first), f"first rotor at idle, t = {min(first):.0f} s", ls=":")
    end = _last_move(result)
    if end is not None and end < df["t"].iloc[-1]:
        _vmark((a1, a2, a3), end, f"set-point ramp ends, t = {end:.0f} s")
    w = sc.environment.wall if sc is not None else None
    if w is not None and w.until is not None and w.until <= df["t"].iloc[-1]:
        _vmark((a1, a2, a3), w.until, f"wall removed, t = {w.until:g} s", ls="-.")
    a1.legend(fontsize=8, loc="upper left")
    a1.grid(alpha=0.3)
    slide = result.meta.get("scenario_name") == "wall-slide"
    fig.suptitle(
        _title(
            result,
            "press and slide: normal force and PWM"
            if slide
            else ("wall push (paper Fig. 5 analogue)"),
        )
    )
    return fig


def plot_fig7(result, vehicle: int = 0):
    """Experiment 2 (Fig. 7): commanded PWM, which rotor sits at idle, roll, position.

    Marked: the roll set-point's steps and the static hover-roll limit of the
    run's vehicle (:func:`phuav.control.limits.max_hover_roll`)."""
    df = result.to_pandas(vehicle)
    n = result.meta.get("n_rotors", 6)
    fig, (a1, a0, a2, a3) = _strip_figure([2.3, 0.8, 2.3, 2.3])
    _pwm(a1, df, n)
    _idle_strip(a0, df, n)
    a2.plot(df["t"], df["roll"], color="k", lw=1.2, label="roll")
    a2.plot(df["t"], df["roll_d"], color="k", lw=0.8, ls="--", label="roll set-point")
    sc = scenario_of(result)
    lim = None
    if sc is not None:
        from phuav.control.limits import max_hover_roll

        lim = _static(max_hover_roll, sc)
    if lim is not None:
        from phuav.app.paper import describe_binding

        deg = np.degrees(lim.value)
        a2.axhline(deg, color="tab:red", ls=":", lw=1.1,
                   label=f"static limit {deg:.1f}° ({describe_binding(lim)})")  # fmt: skip
        a2.set_ylim(top=max(a2.get_ylim()[1], deg + 3.0))
    a2.set_ylabel("Roll [deg]")
    a2.grid(alpha=0.3)
    _setpoint_lines(a3, df, [(f"{c}_cs", f"{c}_d", c) for c in "xyz"])
    a3.set_ylabel(f"{_cs_name(result)} position [m]")
    a3.set_xlabel("Time [s]")
    a3.grid(alpha=0.3)
    steps = df["t"][df["roll_d"].diff().abs() > 1e-9]
    for j, ts in enumerate(steps):
        _vmark((a2, a1, a0, a3), float(ts), "roll set-point steps" if j == 0 else None)
    a2.legend(fontsize=8, loc="upper left")
    fig.suptitle(_title(result, "tilted hover (paper Fig. 7 analogue)"))
    return fig


def _cs_name(result) -> str:
    """What the x_cs columns are, in words: the centre of stiffness Ψ_CS."""
    sc = scenario_of(result)
    if sc is not None and sc.controller.center_of_stiffness == "tip":
        return "Tool-tip"
    if sc is not None:
        return "Body (CoM)"
    return "Control-point"


def _setpoint_lines(ax, df, pairs):
    """Actual (solid) against set-point (dashed) per axis, with a legend for both styles."""
    from matplotlib.lines import Line2D

    for (act, ref, label), col in zip(pairs, ["C0", "C1", "C2"]):
        ax.plot(df["t"], df[act], color=col, lw=1.2, label=label)
        ax.plot(df["t"], df[ref], color=col, lw=0.9, ls="--")
    h, lab = ax.get_legend_handles_labels()
    h += [Line2D([], [], color="0.3", lw=1.2), Line2D([], [], color="0.3", lw=0.9, ls="--")]
    lab += ["actual", "set-point"]
    ax.legend(h, lab, fontsize=8, ncol=5, loc="best")


#: The closed-loop balance of :func:`phuav.sim.results._energy_terms` (docs/model.md
#: §3.6): H_cl + V_wall + E_damp + E_contact − E_wind − E_mismatch − E_ext − E_ref
#: stays at its value at t = 0.  Column, label, sign in that sum.
_BALANCE_TERMS = [
    ("E_damp", "∫ Tᵀ K_d T (damping injection)", +1),
    ("E_contact", "contact dissipation", +1),
    ("E_wind", "wind work", -1),
    ("E_mismatch", "∫ Tᵀ ΔW (actuation ≠ law)", -1),
    ("E_ext", "external work", -1),
    ("E_ref", "set-point work", -1),
]


_ENERGY_UNITS = [("J", 1.0), ("mJ", 1e-3), ("µJ", 1e-6), ("nJ", 1e-9), ("pJ", 1e-12), ("fJ", 1e-15)]


def plot_energy(result, vehicle: int = 0):
    """Stored energies, the balance's flows with their signs, and its residual.

    A term that stays below 0.1 % of the largest stored energy is not drawn
    but named above the flow panel; the residual's unit follows its size."""
    df = result.to_pandas(vehicle)
    fig, (a0, a1, a2) = _figure(3, 2.2)
    closed = "energy" in df and "balance" in df
    stored = [("energy", "H_cl (kinetic + H_p)"), ("V_wall", "wall storage ½ k d²")]
    peaks = {c: float(np.nanmax(np.abs(df[c]))) for c, _ in stored if c in df}
    scale = max(peaks.values(), default=0.0)
    flat = []
    for col, label in stored:
        if col not in peaks:
            continue
        if col != "energy" and peaks[col] <= 1e-3 * max(scale, 1e-12):
            flat.append(label)
            continue
        a0.plot(df["t"], df[col], lw=1.4, label=label)
    if "E_kin" in df and not closed:
        a0.plot(df["t"], df["E_kin"], lw=1.2, label="kinetic")
    a0.set_ylabel("Stored [J]")
    a0.legend(fontsize=8, loc="upper left")
    a0.grid(alpha=0.3)
    ff = "feedforward" in str(result.meta.get("controller", ""))
    for (col, label, sign), color in zip(_BALANCE_TERMS, _ROTOR_COLORS[2:]):
        if col not in df:
            continue
        if ff and col == "E_damp":  # the declared dissipation less the feedforward's power
            label = "∫ Tᵀ (K_d T − W_ff) (damping less the feedforward's work)"
        peak = float(np.nanmax(np.abs(df[col])))
        if peak <= 1e-3 * max(scale, 1e-12):
            flat.append(label.split(" (")[0])
            continue
        a1.plot(df["t"], sign * df[col], lw=1.1, color=color,
                label=f"{'+' if sign > 0 else '−'} {label}")  # fmt: skip
        if col == "E_mismatch" and np.any(df["E_saturation"] != 0):
            a1.plot(df["t"], sign * df["E_saturation"], lw=0.9, ls="--", color=color,
                    label="   of which − ∫ Tᵀ ΔW_c (clipping)")  # fmt: skip
    a1.set_ylabel("Cumulative flow [J]")
    if a1.lines:
        a1.legend(fontsize=7, loc="best", title="sign in the balance", title_fontsize=7)
    if flat:
        a1.set_title("below 0.1 % of the stored energy, not drawn: " + ", ".join(flat),
                     fontsize=7, loc="left")  # fmt: skip
    a1.grid(alpha=0.3)
    col = "balance" if closed else "balance_phys"
    r = df[col].to_numpy()
    top = float(np.nanmax(np.abs(r))) if np.isfinite(r).any() else 0.0
    # a unit that makes the residual's ticks plain numbers (no "1e−8" offset)
    unit, f = next(((u, f) for u, f in _ENERGY_UNITS if top >= f), _ENERGY_UNITS[-1])
    a2.plot(df["t"], r / f, color="k", lw=1.0)
    a2.set_ylabel(f"Residual [{unit}]")
    a2.set_xlabel("Time [s]")
    a2.set_title(
        "H_cl + V_wall + E_damp + E_contact − E_wind − E_mismatch − E_ext − E_ref, "
        "minus its t = 0 value"
        if closed
        else "H_phys − E_act − E_wind − E_ext + E_wall_work, minus its t = 0 value",
        fontsize=7, loc="left",
    )  # fmt: skip
    a2.grid(alpha=0.3)
    fig.suptitle(_title(result, "energy balance"))
    return fig


def plot_overview(result, vehicle: int = 0):
    """Position and attitude against the set-point, thrusts with limits, PWM, energy."""
    df = result.to_pandas(vehicle)
    n = result.meta.get("n_rotors", 6)
    fig, ax = _figure(5, 2.0)
    _setpoint_lines(ax[0], df, [(f"{c}_cs", f"{c}_d", c) for c in "xyz"])
    ax[0].set_ylabel(f"{_cs_name(result)}\nposition [m]")
    _setpoint_lines(ax[1], df, [(c, f"{c}_d", c) for c in ("roll", "pitch", "yaw")])
    ax[1].set_ylabel("Attitude [deg]")
    lo, hi = result.rotor_limits
    handles = _rotor_traces(ax[2], df, "lambda", n)
    idle = ax[2].axhspan(0, float(lo[vehicle].max()), color="0.85", label="below idle", zorder=0)
    top = ax[2].axhline(float(hi[vehicle].min()), color="0.5", ls=":", lw=1.0, label="max thrust")
    ax[2].set_ylabel("Thrust λ [N]")
    _rotor_legend(ax[2], handles, (idle, top))
    ax[2].get_legend().set_title("rotor", prop={"size": 7})
    _pwm(ax[3], df, n)
    if "energy" in df:
        ax[4].plot(df["t"], df["energy"], lw=1.2, label="H_cl (stored)")
    ff = "feedforward" in str(result.meta.get("controller", ""))
    label = (
        "E_damp: ∫ Tᵀ (K_d T − W_ff) (damping less the feedforward's work)"
        if ff
        else ("∫ Tᵀ K_d T (dissipated)")
    )
    ax[4].plot(df["t"], df["E_damp"], lw=1.0, label=label)
    ax[4].set_ylabel("Energy [J]")
    ax[4].set_xlabel("Time [s]")
    ax[4].legend(fontsize=8)
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(_title(result, result.reason(vehicle)))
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
    the ledger, the set-point the controller uses against the commanded one, and,
    when its governor acted, the attitude's yield and the share of the commanded
    move the governor let through."""
    df = result.to_pandas(vehicle)
    n = result.meta.get("n_rotors", 6)
    governed = "ctrl_att_yield" in df and (
        df["ctrl_att_yield"].abs().max() > 0 or df["ctrl_gov_s"].min() < 1.0
    )
    fig, axes = _figure(5 if governed else 4, 2.2)
    a0, a1, a2, a3 = axes[:4]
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
    limited = "tank- and governor" if governed else "tank"
    moved = [a for j, a in enumerate("xyz")
             if df[f"{a}_d"].std() > 0 or df[f"ctrl_sp_{9 + j}"].std() > 0]  # fmt: skip
    for j, axis in enumerate("xyz"):
        c = _ROTOR_COLORS[j]
        if axis in moved:
            a3.plot(df["t"], df[f"{axis}_d"], lw=1.0, color=c, ls="--", label=f"{axis} commanded")
            a3.plot(df["t"], df[f"ctrl_sp_{9 + j}"], lw=1.3, color=c,
                    label=f"{axis} virtual ({limited}-limited)")  # fmt: skip
        elif not moved:  # a set-point that holds: how far the vehicle is from it
            a3.plot(df["t"], df[f"{axis}_cs"] - df[f"{axis}_d"], lw=1.1, color=c,
                    label=f"{axis} actual − set-point")  # fmt: skip
    a3.set_ylabel(f"{_cs_name(result)} " + ("set-point [m]" if moved else "position error [m]"))
    a3.legend(fontsize=8, loc="upper left")
    a3.grid(alpha=0.3)
    if governed:
        a4 = axes[4]
        a4.plot(df["t"], np.degrees(df["ctrl_att_yield"]), lw=1.3, color="tab:purple")
        a4.set_ylabel("Attitude yield [deg]", color="tab:purple")
        a4b = a4.twinx()
        a4b.plot(df["t"], df["ctrl_gov_s"], lw=0.8, color="tab:gray")
        a4b.set_ylabel("Move let through", color="tab:gray")
        a4b.set_ylim(-0.05, 1.05)
        a4.grid(alpha=0.3)
    axes[-1].set_xlabel("Time [s]")
    fig.suptitle(_title(result, "energy tank"))
    return fig


def plot_tracking(result, vehicle: int = 0):
    """A tracked reference: the path in the horizontal plane (actual against the
    reference), the position and attitude errors of Ψ_CS against the set-point
    at each tick, and the commanded PWM."""
    from matplotlib.figure import Figure

    from phuav.app.paper import tracking_error_series

    df = result.to_pandas(vehicle)
    n = result.meta.get("n_rotors", 6)
    fig = Figure(figsize=(8.0, 8.2), layout="constrained")
    gs = fig.add_gridspec(3, 2, height_ratios=[2.6, 1.6, 1.6])
    a0 = fig.add_subplot(gs[0, :])
    a0.plot(df["x_d"], df["y_d"], "k--", lw=1.0, label="reference")
    a0.plot(df["x_cs"], df["y_cs"], lw=1.0, color="tab:blue", label="actual (Ψ_CS)")
    a0.set_aspect("equal", adjustable="datalim")
    a0.set_xlabel("x [m]")
    a0.set_ylabel("y [m]")
    a0.legend(fontsize=8, loc="upper right")
    a0.grid(alpha=0.3)
    a1 = fig.add_subplot(gs[1, :])
    pos, ang = tracking_error_series(df)
    a1.plot(df["t"], 1e3 * pos, lw=1.0, color="tab:blue")
    a1.set_ylabel("Position error [mm]", color="tab:blue")
    a1b = a1.twinx()
    a1b.plot(df["t"], ang, lw=0.8, color="tab:orange")
    a1b.set_ylabel("Attitude error [deg]", color="tab:orange")
    a1.grid(alpha=0.3)
    a2 = fig.add_subplot(gs[2, :], sharex=a1)
    _pwm(a2, df, n)
    a2.set_xlabel("Time [s]")
    ff = "with" if "feedforward" in str(result.meta.get("controller", "")) else "without"
    fig.suptitle(_title(result, f"tracking, {ff} the feedforward"))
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
    if kind == "figure-eight":
        figs["tracking"] = plot_tracking(result, vehicle)
    if kind == "wall-slide":
        figs["fig5_force_pwm"] = plot_fig5(result, vehicle)
        figs["tracking"] = plot_tracking(result, vehicle)
    paths = []
    for name, fig in figs.items():
        p = d / f"{name}.png"
        fig.savefig(p, dpi=110)
        paths.append(p)
    return paths
