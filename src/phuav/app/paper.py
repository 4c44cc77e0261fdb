"""Paper versus simulation: what the paper reports beside what the run gives.

A scenario's ``[[paper.compare]]`` entries name a quantity, the paper's value
as the paper states it (text: "≈ 10 N", "about 40 s") and a *metric* of this
module that computes the run's value of the same quantity.  :func:`compare`
evaluates them; the CLI prints the table, ``metadata.json`` keeps it under
``paper`` and ``phuav report`` shows it.  The metrics read the log (the
columns of ``log.csv``) and, for the static limits, the scenario's vehicle
(:mod:`phuav.control.limits`); each says in words what it measured, so that a
row is never a bare number.
"""

from __future__ import annotations

import numpy as np

__all__ = ["METRICS", "compare", "record"]


def _after(df, c):
    """Rows of the log from ``c.after`` s on (all rows when it is not given)."""
    return df if c.after is None else df[df["t"] >= c.after]


def _idle_time(df, k):
    """Total and longest contiguous time (s) that rotor k's command sits at
    zero PWM (its idle thrust, the lower limit), from the rows given."""
    t = df["t"].to_numpy()
    if len(t) < 2:
        return 0.0, 0.0
    dt = float(np.median(np.diff(t)))
    off = df[f"pwm_{k}"].to_numpy() <= 0.0
    total = float(off.sum()) * dt
    longest = run = 0
    for o in off:
        run = run + 1 if o else 0
        longest = max(longest, run)
    return total, longest * dt


def _plateau_force(df, res, sc, c):
    d = _after(df, c)
    return (
        f"{d['force_normal'].mean():.2f} N mean from t = {d['t'].iloc[0]:.0f} s "
        f"(peak {df['force_normal'].max():.2f} N, sensor peak {df['force_measured'].max():.2f} N)"
    )


def _rotors_at_idle(df, res, sc, c):
    d = _after(df, c)
    n = res.meta.get("n_rotors", 6)
    rows = [(k, *_idle_time(d, k)) for k in range(1, n + 1)]
    rows = [r for r in rows if r[1] > 0.0]
    span = float(d["t"].iloc[-1] - d["t"].iloc[0]) if len(d) else 0.0
    if not rows:
        return f"none in {span:.0f} s"
    rows.sort(key=lambda r: -r[1])
    return "; ".join(f"rotor {k} for {tot:.1f} s" for k, tot, _ in rows) + f" (of {span:.0f} s)"


def _rotor_off(df, res, sc, c):
    tot, longest = _idle_time(_after(df, c), c.rotor)
    return f"rotor {c.rotor}: {tot:.1f} s in all, longest stretch {longest:.1f} s"


def _mean_roll(df, res, sc, c):
    d = _after(df, c)
    drift = np.hypot(d["x_cs"] - d["x_d"], d["y_cs"] - d["y_d"]).max()
    return f"{d['roll'].mean():.2f}° mean (largest horizontal drift {drift:.3f} m)"


def describe_binding(lim) -> str:
    """'rotors 2, 5 at idle' / 'rotors 3, 6 at full thrust': which limit binds."""
    parts = []
    for side, words in (("lower", "at idle"), ("upper", "at full thrust")):
        ks = [str(k) for k, s in lim.binding if s == side]
        if ks:
            parts.append(f"rotor{'s' if len(ks) > 1 else ''} {', '.join(ks)} {words}")
    return " and ".join(parts) or "no rotor binds"


def _static_push(df, res, sc, c):
    from phuav.app.schema import build_vehicle
    from phuav.control.limits import max_push_force

    lim = max_push_force(build_vehicle(sc))
    return f"{lim.value:.2f} N (static analysis), {describe_binding(lim)}"


def _static_roll(df, res, sc, c):
    from phuav.app.schema import build_vehicle
    from phuav.control.limits import max_hover_roll

    lim = max_hover_roll(build_vehicle(sc))
    return f"{np.degrees(lim.value):.1f}° (static analysis), {describe_binding(lim)}"


def _hcl_rise(df, res, sc, c):
    if "energy" not in df:
        return "not available (the controller declares no energy)"
    h = df["energy"].to_numpy()
    rise = float(np.max(h - np.minimum.accumulate(h)))
    kind = "ideal" if sc.ideal else "realistic: noise, latency, motor lag and clipping"
    return f"largest rise {rise:.2e} J of {h[0]:.2f} J ({kind})"


def _convergence(df, res, sc, c):
    s = res.summary()
    return (
        f"at t = {res.t[-1]:g} s: position error {s['final_position_error_m'] * 1e3:.3g} mm, "
        f"attitude error {s['final_attitude_error_deg']:.3g}°"
    )


def _observer_force(df, res, sc, c):
    from phuav.sim.results import observer_metrics

    o = sc.sensing.observer
    if not o.enabled:
        return "no observer in this run (sensing.observer.enabled = false)"
    m = observer_metrics(res, sc.environment.wall.normal, c.after)
    gain = o.gain if isinstance(o.gain, float) else max(o.gain[3:])
    return (
        f"RMS error {m['rms_error_N']:.3f} N from t = {c.after:.0f} s "
        f"(mean {m['mean_error_N']:+.3f} N); lag on the ramp {m['ramp_lag_s']:.2f} s "
        f"(1/K_O = {1.0 / gain:.2f} s)"
    )


def tracking_error_series(df) -> tuple[np.ndarray, np.ndarray]:
    """Position (m) and attitude (deg) error of Ψ_CS against the reference (the
    log's x_d … yaw_d, the set-point at each tick), at every logged tick."""
    from phuav.lie import se3

    pos = df[["x_cs", "y_cs", "z_cs"]].to_numpy() - df[["x_d", "y_d", "z_d"]].to_numpy()
    a = np.radians(df[["roll", "pitch", "yaw"]].to_numpy())
    ad = np.radians(df[["roll_d", "pitch_d", "yaw_d"]].to_numpy())
    R = se3.rpy_to_R(a[:, 0], a[:, 1], a[:, 2])
    Rd = se3.rpy_to_R(ad[:, 0], ad[:, 1], ad[:, 2])
    ang = np.degrees(np.linalg.norm(se3.so3_log(np.swapaxes(Rd, -1, -2) @ R), axis=-1))
    return np.linalg.norm(pos, axis=1), ang


def tracking_errors(df, after: float) -> tuple[float, float]:
    """RMS position (m) and attitude (deg) error of :func:`tracking_error_series`
    from ``after`` s on, while the reference moves (up to its last change)."""
    ref = df[["x_d", "y_d", "z_d", "roll_d", "pitch_d", "yaw_d"]].to_numpy()
    moved = np.flatnonzero(np.any(np.diff(ref, axis=0) != 0.0, axis=1))
    t = df["t"].to_numpy()
    end = t[moved[-1] + 1] if len(moved) else t[-1]
    m = (t >= after) & (t <= end)
    pos, ang = tracking_error_series(df)
    return float(np.sqrt(np.mean(pos[m] ** 2))), float(np.sqrt(np.mean(ang[m] ** 2)))


def _tracking_text(df, sc, after):
    e_p, e_a = tracking_errors(df, after)
    ff = "with" if sc.controller.feedforward else "without"
    return f"{ff} feedforward: RMS {e_p * 1e3:.1f} mm, {e_a:.2f}° (from t = {after:g} s)"


def _tracking(df, res, sc, c):
    return _tracking_text(df, sc, c.after or 0.0)


def _tracking_switched(df, res, sc, c):
    from phuav.app.api import simulate

    ctrl = sc.controller.model_copy(update={"feedforward": not sc.controller.feedforward})
    # the second run without its own table (which would run this metric again)
    paper = sc.paper.model_copy(update={"compare": []})
    other = sc.model_copy(update={"controller": ctrl, "paper": paper})
    return _tracking_text(simulate(other, quiet_warnings=True).to_pandas(), other, c.after or 0.0)


def slide_errors(df, after: float, until: float) -> tuple[float, float]:
    """While sliding (``after`` ≤ t ≤ ``until``): the RMS error (N) of the true
    normal force against the force loop's target (``ctrl_target``), and the RMS
    distance (m) of the tip from the reference along the wall (its x, y, z
    errors less their normal part are all tangential for an axis-aligned wall;
    here: the norm of the error in the wall's plane, the plane of y and z)."""
    d = df[(df["t"] >= after) & (df["t"] <= until)]
    f = d["force_normal"].to_numpy() - d["ctrl_target"].to_numpy()
    tang = np.hypot(d["y_cs"] - d["y_d"], d["z_cs"] - d["z_d"]).to_numpy()
    return float(np.sqrt(np.mean(f**2))), float(np.sqrt(np.mean(tang**2)))


def _slide(df, res, sc, c):
    if "ctrl_target" not in df:
        return "no force loop in this run (controller.force.enabled = false)"
    e_f, e_t = slide_errors(df, c.after or 0.0, c.until if c.until is not None else np.inf)
    src = "the observer's estimate" if sc.sensing.observer.as_sensed else "the F/T sensor"
    text = (
        f"force from {src}: normal-force RMS error {e_f:.3f} N, tangential error RMS "
        f"{e_t * 1e3:.1f} mm (t = {c.after:g}–{c.until:g} s)"
    )
    if "W_est" in res.series and sc.environment.wall is not None:
        from phuav.sim.results import observer_normal_force

        m = (df["t"] >= c.after) & (df["t"] <= c.until)
        est = observer_normal_force(res, sc.environment.wall.normal)[m.to_numpy()]
        e_o = float(np.sqrt(np.mean((est - df["force_normal"][m].to_numpy()) ** 2)))
        text += f"; the observer's normal force against the true one: RMS {e_o:.3f} N"
    return text


def _stable(df, res, sc, c):
    return ("yes: " if res.ok else "NO: ") + res.reason()


#: metric name → function(log, result, scenario, entry) → the run's value, in words.
METRICS = {
    "plateau_force": _plateau_force,
    "rotors_at_idle": _rotors_at_idle,
    "rotor_off": _rotor_off,
    "mean_roll": _mean_roll,
    "static_push_limit": _static_push,
    "static_roll_limit": _static_roll,
    "hcl_rise": _hcl_rise,
    "convergence": _convergence,
    "stable": _stable,
    "observer_force": _observer_force,
    "tracking": _tracking,
    "tracking_switched": _tracking_switched,
    "slide": _slide,
}


def compare(result, sc) -> list[dict]:
    """The rows ``{quantity, paper, simulation}`` of the scenario's
    ``[[paper.compare]]`` entries for this run (vehicle 0); [] without any."""
    if not sc.paper.compare:
        return []
    df = result.to_pandas(0)
    t_end = float(df["t"].iloc[-1])
    rows = []
    for c in sc.paper.compare:
        if c.after is not None and t_end < c.after:  # --duration cut the run short
            sim = f"not reached: the log ends at t = {t_end:g} s, before {c.after:g} s"
        elif c.rotor is not None and c.rotor > int(result.meta.get("n_rotors", 6)):
            sim = f"not available: the vehicle has no rotor {c.rotor}"
        else:
            try:  # a row that cannot be computed must not cost the run its results
                sim = METRICS[c.metric](df, result, sc, c)
            except (ValueError, KeyError, ArithmeticError) as e:
                sim = f"not available: {str(e).splitlines()[0] if str(e) else type(e).__name__}"
        rows.append({"quantity": c.quantity, "paper": c.paper, "simulation": sim})
    return rows


def record(result, sc) -> None:
    """Keep the scenario's paper notes and table in ``result.meta["paper"]``
    (so ``metadata.json`` and the report carry them)."""
    if sc.paper.notes or sc.paper.compare:
        result.meta["paper"] = {"notes": sc.paper.notes, "compare": compare(result, sc)}
