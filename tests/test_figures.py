"""Figures that read like the paper's ([5/6], items 2, 5, 7 and 8): every trace the
legend names is visible, limits and phases marked, titles that say ideal or
realistic, the animation's wall, contact and video, the paper-versus-simulation
table, and the sweep's labels with units.

Tolerances: pixel counts and image fractions are thresholds between what a correct
figure shows (observed, noted at each) and what the failure shows (0: a hidden
trace, a missing wall or contact), set a factor 1.5–2.5 below the observed value so
another matplotlib's antialiasing does not trip them; the limits drawn are the
README's numbers to the digits it prints (9.62 N, 25.92°); times read from the
scenario are exact.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from PIL import Image

import phuav
from phuav.app import paper, plotting
from phuav.app.animation import CONTACT_COLOR, animate
from phuav.app.schema import ScenarioError, field_unit, load_scenario, scenario_source
from phuav.app.sweep.summary import axis_label, plot_summary
from test_cli import cli


def _pixels_of(rgb, color, tol=0.06):
    """How many pixels of an (H, W, 3) image in [0, 1] are within ``tol`` of ``color``."""
    return int((np.abs(rgb - np.asarray(to_rgb(color))).max(axis=-1) < tol).sum())


def _render(fig):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3] / 255.0


@pytest.fixture(scope="module")
def wall_push():
    """wall-push into the push phase: the tip touches from t ≈ 20.5 s and presses
    from t = 30 s (the set-point moves into the wall); ~0.6 N at t = 36 s."""
    return phuav.simulate(phuav.scenario("wall-push", duration=36.0), quiet_warnings=True)


def test_coinciding_rotor_traces_stay_visible():
    """The worst case of the Fig. 7 analogue: six identical noisy PWM traces.
    Drawn one over the other in one style, only the last would show; with a
    marker per rotor at staggered times each rotor keeps pixels of its colour."""
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 220.0, 0.01)
    y = 45.0 + rng.normal(0.0, 1.0, t.size)
    df = pd.DataFrame({"t": t, **{f"pwm_{k}": y for k in range(1, 7)}})
    fig = Figure(figsize=(8.0, 2.6), dpi=110)
    ax = fig.subplots()
    plotting._pwm(ax, df, 6)
    ax.get_legend().remove()  # count the traces, not the legend's samples
    img = _render(fig)
    counts = [_pixels_of(img, plotting._ROTOR_COLORS[k]) for k in range(6)]
    # 14 markers of 5 pt per rotor: observed 255–385 pixels for each of rotors 1–5
    # (2136 for rotor 6, drawn last); without the markers rotors 1–5 have 0.  The
    # threshold is 2.5× below the smallest count
    assert min(counts) > 100, counts
    # and the legend has an entry per rotor with its own marker
    fig2 = Figure()
    ax2 = fig2.subplots()
    plotting._pwm(ax2, df, 6)
    markers = [h.get_marker() for h in ax2.get_legend().legend_handles]
    assert len(set(markers)) == 6


def test_fig5_marks_the_static_limit_the_first_idle_rotor_and_the_ramp(wall_push):
    res = phuav.simulate(phuav.scenario("wall-push", duration=120.0), quiet_warnings=True)
    fig = plotting.plot_fig5(res)
    a1 = fig.axes[0]
    labels = {line.get_label(): line for line in a1.get_lines()}
    limit = next(v for k, v in labels.items() if k.startswith("static limit"))
    # 9.62 N: the level-hover push limit derived in docs/limits.md (test_limits), to
    # half the last digit the README prints; observed 9.6218
    assert limit.get_ydata()[0] == pytest.approx(9.62, abs=0.005)
    assert "rotors 2, 5 at idle" in limit.get_label()
    ramp = next(v for k, v in labels.items() if k.startswith("set-point ramp ends"))
    assert ramp.get_xdata()[0] == 115.0  # wall-push.toml's last keyframe
    first = next(v for k, v in labels.items() if k.startswith("first rotor at idle"))
    # a window, not an accuracy: the ramp's last 15 s (the static demand K_t d reaches
    # the 9.62 N limit at t ≈ 110 s; observed 106.6 s)
    assert 100.0 < first.get_xdata()[0] < 115.0
    assert "(realistic)" in fig.get_suptitle()
    # the sensor is drawn wider than the true force and under it: both visible
    sensor, true = labels["F/T sensor (measured)"], labels["contact force (true)"]
    assert sensor.get_linewidth() > 2 * true.get_linewidth()
    assert sensor.get_zorder() <= true.get_zorder()


def test_fig7_marks_the_roll_steps_and_the_roll_limit():
    res = phuav.simulate(phuav.scenario("tilted-hover", duration=140.0), quiet_warnings=True)
    fig = plotting.plot_fig7(res)
    roll = fig.axes[2]
    labels = {line.get_label(): line for line in roll.get_lines()}
    limit = next(v for k, v in labels.items() if k.startswith("static limit"))
    # phuav limits (README): +25.92 deg, to half its last digit; observed 25.9167
    assert limit.get_ydata()[0] == pytest.approx(25.92, abs=0.005)
    steps = sorted(
        line.get_xdata()[0] for line in roll.get_lines() if line.get_linestyle() == "--"
        and len(set(line.get_xdata())) == 1
    )  # fmt: skip
    assert steps == [50.0, 130.0]  # tilted-hover.toml's keyframe times, drawn exactly


def test_titles_say_ideal_or_realistic(tmp_path):
    ideal = phuav.simulate(phuav.scenario("free-flight", duration=0.5, ideal=True))
    real = phuav.simulate(phuav.scenario("free-flight", duration=0.5))
    for fn in (plotting.plot_overview, plotting.plot_energy):
        assert "(ideal)" in fn(ideal).get_suptitle()
        assert "(realistic)" in fn(real).get_suptitle()


def test_the_energy_figure_names_flat_terms_and_shows_signs(wall_push):
    fig = plotting.plot_energy(wall_push)
    flows = fig.axes[1]
    drawn = [line.get_label() for line in flows.get_lines()]
    assert "+ ∫ Tᵀ K_d T (damping injection)" in drawn
    assert "− set-point work" in drawn
    # no wind in wall-push: named as negligible, not drawn as a flat line
    assert "wind work" in flows.get_title(loc="left")
    assert not any("wind" in d for d in drawn)
    # the residual (~1e-9 J here) in a unit that needs no offset text
    res_ax = fig.axes[2]
    assert res_ax.get_ylabel() in ("Residual [nJ]", "Residual [pJ]", "Residual [µJ]")
    _render(fig)
    assert res_ax.yaxis.get_offset_text().get_text() == ""


def test_the_animation_draws_the_wall_the_contact_and_writes_an_mp4(wall_push, tmp_path):
    """Frame 0 (t = 0, no contact) and the last frame (t = 36 s, in contact):
    the wall's grey is there with the scenario and not without it, and the
    contact's colour only on the frame in contact."""
    paths = animate(wall_push, [tmp_path / "a.gif", tmp_path / "a.mp4"], max_frames=3, dpi=100)
    with Image.open(paths[0]) as im:
        assert im.size == (640, 560)  # FIGSIZE 6.4 x 5.6 in at 100 dpi
        im.seek(0)
        first = np.asarray(im.convert("RGB")) / 255.0
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB")) / 255.0
    bare = type(wall_push)(**{**wall_push.__dict__, "meta": {}})
    p = animate(bare, tmp_path / "bare.gif", max_frames=3, dpi=100)
    with Image.open(p) as im:
        nowall = np.asarray(im.convert("RGB")) / 255.0
    # the wall, a translucent grey square across the view: a large region of
    # frame 0 that is darker with the scenario than without it (legend aside)
    # (observed: 12.4 % of the view right of the legend, threshold 8 %; no wall: 0)
    darker = (nowall - first).mean(axis=-1) > 0.02
    assert darker[:, 120:].sum() > 0.08 * darker[:, 120:].size  # right of the legend
    legend_only = _pixels_of(first, CONTACT_COLOR, 0.08)  # no contact at t = 0: the legend
    assert _pixels_of(nowall, CONTACT_COLOR, 0.08) == 0  # no wall: no contact entry at all
    # the contact point and force: observed 78 pixels more than the legend's 152
    assert _pixels_of(last, CONTACT_COLOR, 0.08) > legend_only + 30
    mp4 = paths[1].read_bytes()
    assert mp4[4:8] == b"ftyp" and len(mp4) > 1000
    import imageio_ffmpeg

    n, _ = imageio_ffmpeg.count_frames_and_secs(str(paths[1]))
    assert n == 3


def test_an_mp4_without_the_video_extra_names_it(wall_push, tmp_path, monkeypatch):
    import phuav.app.animation as anim

    monkeypatch.setattr(anim, "mp4_available", lambda: False)
    with pytest.raises(ModuleNotFoundError, match=r'pip install "phuav\[video\]"'):
        anim.animate(wall_push, tmp_path / "a.mp4")


# ------------------------------------------------------------ paper vs simulation
def test_idle_time_counts_total_and_longest_stretch():
    """Rotor 4 at 0 % for rows 2-4 and 7-8 of ten rows 0.5 s apart: 2.5 s in
    all, the longest stretch 1.5 s (counted by hand)."""
    pwm = [5, 5, 0, 0, 0, 3, 0, 0, 4, 4]
    df = pd.DataFrame({"t": np.arange(10) * 0.5, "pwm_4": pwm})
    assert paper._idle_time(df, 4) == (2.5, 1.5)  # sums of 0.5 s: exact


def test_the_paper_table_is_printed_kept_and_reported(tmp_path):
    r = cli("run", "tilted-hover", "--duration", "140", "--no-plots", "--out", "t", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "paper vs simulation" in r.stdout
    meta = json.loads((tmp_path / "t" / "metadata.json").read_text())
    rows = {row["quantity"]: row for row in meta["paper"]["compare"]}
    off = rows["rotor 4 commanded to zero for t ≥ 130 s"]
    assert off["paper"] == "about 40 s (Fig. 7)"
    assert off["simulation"].startswith("rotor 4: ")
    assert "° mean" in rows["roll held for t ≥ 130 s"]["simulation"]
    rep = cli("report", "t", cwd=tmp_path)
    assert rep.returncode == 0, rep.stderr
    html = (tmp_path / "t" / "report.html").read_text()
    assert "Paper versus simulation" in html and "about 40 s (Fig. 7)" in html


def test_a_paper_row_past_the_end_of_a_short_run_says_so():
    sc = load_scenario("wall-push", ["duration=2"])
    res = phuav.simulate(sc, quiet_warnings=True)
    rows = {row["quantity"]: row["simulation"] for row in paper.compare(res, sc)}
    assert rows["normal force at the plateau"].startswith("not reached: the log ends at t = 2 s")
    assert rows["stable at the actuator limit"].startswith("yes: finished")


def test_an_unknown_paper_metric_is_one_line():
    with pytest.raises(ScenarioError, match="metric 'peak' is not one of"):
        load_scenario("free-flight", ['paper.compare=[{quantity="a", paper="b", metric="peak"}]'])


# ------------------------------------------------------------------ sweep figure
def test_sweep_summary_labels_carry_units():
    assert field_unit("vehicle.mass") == "kg"
    assert field_unit("vehicle.J") == "kg m^2"
    assert field_unit("environment.wind.gust_std") == "m/s"
    assert field_unit("vehicle.preset") == ""
    assert axis_label("max_force_normal_N") == "max force normal [N]"
    assert axis_label("controller.K_t[0]") == "controller.K_t[0] [N/m]"
    assert axis_label("vehicle.mass", scaled=True) == "vehicle.mass [× scenario's]"
    df = pd.DataFrame({
        "vehicle.mass": np.linspace(1.5, 2.0, 12), "sensing.latency": np.linspace(0, 0.02, 12),
        "final_position_error_m": np.linspace(0.001, 0.002, 12), "converged": [True] * 12,
    })  # fmt: skip
    fig = plot_summary(df, ["vehicle.mass", "sensing.latency"], title="t")
    xl = [ax.get_xlabel() for ax in fig.axes if ax.get_visible()]
    assert xl == ["final position error [m]", "vehicle.mass [kg]", "sensing.latency [s]"]
    for ax in fig.axes[:3]:
        assert len(ax.get_xticks()) <= 7  # MaxNLocator(5) gives at most 6-7 ticks


def test_a_folder_named_like_a_builtin_does_not_hide_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "wall-push").mkdir()  # as a run's output folder in the working directory
    text, path = scenario_source("wall-push")
    assert path is None and "wall" in text
    (tmp_path / "mine.toml").mkdir()
    with pytest.raises(ScenarioError, match="is a folder, not a scenario file"):
        scenario_source("mine.toml")


def test_a_paper_row_that_cannot_be_computed_says_so_and_costs_nothing():
    """A rotor the vehicle lacks, and a vehicle too heavy to hover statically
    (no static limit exists): the rows say "not available", the figures are
    drawn without the limit line, and the run keeps its results."""
    rows = '[{quantity="q", paper="p", metric="rotor_off", rotor=7}]'
    sc = load_scenario("wall-push", ["duration=0.5", f"paper.compare={rows}"])
    res = phuav.simulate(sc, quiet_warnings=True)
    no7 = "not available: the vehicle has no rotor 7"
    assert res.meta["paper"]["compare"][0]["simulation"] == no7
    # 8 kg: more than the six rotors can hold level (betaX still hovers at 6 kg)
    sc2 = load_scenario("wall-push", ["duration=0.5", "vehicle.mass=8.0"])
    res2 = phuav.simulate(sc2, quiet_warnings=True)
    got = {r["quantity"]: r["simulation"] for r in res2.meta["paper"]["compare"]}
    assert got["largest push of the vehicle (level hover)"].startswith("not available: ")
    fig = plotting.plot_fig5(res2)
    assert not any(line.get_label().startswith("static limit") for line in fig.axes[0].get_lines())


def test_the_limit_rows_say_which_limit_binds():
    """A 4 kg betaX pushes until rotors 3 and 6 reach full thrust, not idle."""
    sc = load_scenario("wall-push", ["duration=0.5", "vehicle.mass=4.0"])
    got = {r["quantity"]: r["simulation"] for r in paper.compare(
        phuav.simulate(sc, quiet_warnings=True), sc)}  # fmt: skip
    assert got["largest push of the vehicle (level hover)"].endswith("rotors 3, 6 at full thrust")
