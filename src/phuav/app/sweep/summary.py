"""A sweep's results at a glance: the summary figure and a few lines of text."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["plot_summary", "summary_text"]


def _outcome_to_plot(df) -> str:
    f = df.get("max_force_normal_N")
    if f is not None and np.nanmax(np.r_[f.to_numpy(dtype=float), 0.0]) > 0:
        return "max_force_normal_N"
    return "final_position_error_m"


#: A summary column's unit, from the suffix of its name (results.RunStats).
_SUFFIX_UNITS = {"_N": "N", "_m": "m", "_s": "s", "_deg": "deg", "_J": "J", "_m_s": "m/s"}


def axis_label(name: str, scaled: bool = False) -> str:
    """A readable axis label with its unit: ``"max_force_normal_N"`` → ``"max force
    normal [N]"``, ``"vehicle.mass"`` → ``"vehicle.mass [kg]"``; a ``scale:``
    input (``scaled``), whose column is the factor: ``"vehicle.mass [× scenario's]"``."""
    if scaled:
        return f"{name} [× scenario's]"
    if "." in name:
        from phuav.app.schema import field_unit

        # a varied input: keep its dotted name (what --vary takes), add the unit
        base = name.split("[")[0]
        unit = field_unit(base)
        return f"{name} [{unit}]" if unit else name
    for suffix in sorted(_SUFFIX_UNITS, key=len, reverse=True):
        if name.endswith(suffix):
            return f"{name[: -len(suffix)].replace('_', ' ')} [{_SUFFIX_UNITS[suffix]}]"
    return name.replace("_", " ")


def _few_ticks(ax):
    """At most five labelled ticks per linear axis, so that labels never overlap."""
    from matplotlib.ticker import MaxNLocator

    for axis, scale in ((ax.xaxis, ax.get_xscale()), (ax.yaxis, ax.get_yscale())):
        if scale == "linear":
            axis.set_major_locator(MaxNLocator(nbins=5))
    ax.tick_params(labelsize=8)


def plot_summary(
    df, inputs: list[str], path=None, *, outcome: str | None = None, title="", scaled=()
):
    """Histogram of an outcome and its scatter against every varied input.

    Converged runs are blue, the others red.  ``outcome`` defaults to the
    largest contact force when there was contact, else the final position
    error (log scale when it spans more than a factor 100).  ``scaled``: the
    inputs drawn as factors (``--vary FIELD=scale:...``).  Returns the
    :class:`matplotlib.figure.Figure` (saved to ``path`` when given).
    """
    from matplotlib.figure import Figure

    outcome = outcome or _outcome_to_plot(df)
    if outcome not in df.columns:
        raise ValueError(f"outcome {outcome!r} is not a column; pick one of {list(df.columns)}")
    y = df[outcome].to_numpy(dtype=float)
    ok = df["converged"].to_numpy(dtype=bool) if "converged" in df else np.zeros(len(df), bool)
    fin = np.isfinite(y)
    k = 1 + len(inputs)
    ncol = min(k, 3)
    nrow = math.ceil(k / ncol)
    fig = Figure(figsize=(4.2 * ncol, 3.3 * nrow), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    groups = [(ok, "tab:blue", "converged"), (~ok, "tab:red", "not converged")]
    ax = axes[0]
    data = [y[m & fin] for m, _, _ in groups]
    nb = min(30, max(5, int(np.sqrt(fin.sum())) + 1))
    log = bool(fin.any() and np.all(y[fin] > 0) and y[fin].max() > 100 * y[fin].min())
    if fin.any():
        if log:
            bins = np.geomspace(y[fin].min(), y[fin].max(), nb + 1)
            ax.set_xscale("log")
        else:
            bins = np.histogram_bin_edges(y[fin], bins=nb)
        ax.hist(
            data,
            bins=bins,
            stacked=True,
            color=[c for _, c, _ in groups],
            label=[f"{lab} ({int(m.sum())})" for m, _, lab in groups],
        )
    ax.set_xlabel(axis_label(outcome))
    ax.set_ylabel("runs")
    _few_ticks(ax)
    lost = int((~fin).sum())
    ax.set_title(f"{title}" + (f" ({lost} not finite, not shown)" if lost else ""), fontsize=9)
    if fin.any():
        ax.legend(fontsize=8)
    for ax, name in zip(axes[1:], inputs):
        x = df[name].to_numpy()
        if x.dtype == bool:
            x = x.astype(int)
        for m, c, lab in groups:
            sel = m & fin
            if sel.any():
                ax.scatter(x[sel], y[sel], s=14, color=c, alpha=0.8, label=lab)
        ax.set_xlabel(axis_label(name, name in scaled))
        ax.set_ylabel(axis_label(outcome))
        if log:
            ax.set_yscale("log")
        _few_ticks(ax)
    for ax in axes[k:]:
        ax.set_visible(False)
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig


def summary_text(df) -> str:
    """A few lines on a sweep's table: runs, converged, diverged, throughput."""
    n = len(df)
    conv = int(df["converged"].sum())
    status = df["status"].value_counts()
    div = int(sum(v for k, v in status.items() if str(k).startswith("diverged")))
    lines = [
        f"{df.attrs.get('scenario', 'sweep')}: {n} runs, {conv} converged "
        f"({100.0 * conv / max(n, 1):.1f} %), {div} diverged"
    ]
    other = {k: int(v) for k, v in status.items() if k in ("invalid", "error")}
    if other:
        lines.append("  " + ", ".join(f"{v} {k}" for k, v in other.items()) + " (see 'reason')")
    ex = df.attrs.get("executed")
    if ex is not None:
        if ex:
            lines.append(
                f"  ran {ex} runs in {df.attrs['wall_time_s']:.1f} s wall time "
                f"({df.attrs['runs_per_s']:.2f} runs/s, workers: {df.attrs['workers']})"
            )
        else:
            lines.append("  all runs were already done (resumed); nothing ran")
    if "out" in df.attrs:
        lines.append(f"  wrote {df.attrs['out']}/results.parquet")
    return "\n".join(lines)
