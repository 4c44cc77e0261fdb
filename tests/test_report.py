"""The HTML report of a run's folder, and the 3D animation.

The report must be one self-contained page (no network, no external file):
checked on its text, then rendered in headless Chromium, whose dumped DOM
carries the page's own record of how many images decoded and of any script
error.  Without a Chromium binary (``sh tools/ensure-chromium`` installs one
when it can) the browser tests are skipped, except in CI (``CI`` set, as
``.ci/run`` does), where they fail.
"""

from __future__ import annotations

import base64
import html
import json
import os
import re
import shutil
import subprocess
import tomllib

import pytest

import phuav
from phuav.app.animation import animate
from phuav.app.plotting import save_figures
from phuav.app.report import to_toml, write_report

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
#: In CI (``CI`` set, as ``.ci/run`` does) a missing Chromium fails these tests
#: instead of skipping them: a skip there would pass the build silently.
_MISSING = "no chromium or chromium-browser on PATH (run `sh tools/ensure-chromium`)"
if CHROMIUM is None and os.environ.get("CI"):

    def needs_chromium(fn):
        def fail(*a, **k):
            pytest.fail(f"{_MISSING}; CI must render the report (tools/ensure-chromium "
                        "could not install it: see its message above)")  # fmt: skip

        fail.__name__ = fn.__name__
        return fail

else:
    needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason=_MISSING)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    res = phuav.simulate(phuav.scenario("wall-push", duration=3.0), quiet_warnings=True)
    d = tmp_path_factory.mktemp("wall-push")
    res.save(d)
    save_figures(res, d, kind="wall-push")
    return d


@pytest.fixture(scope="module")
def page(run_dir):
    path = write_report(run_dir)
    return path, path.read_text(encoding="utf-8")


def _drop_none(x):
    if isinstance(x, dict):
        return {k: _drop_none(v) for k, v in x.items() if v is not None}
    if isinstance(x, list):
        return [_drop_none(v) for v in x if v is not None]
    return x


# ------------------------------------------------------------------ the page's text
def test_report_is_one_self_contained_page(run_dir, page):
    path, text = page
    assert path == run_dir / "report.html" and path.stat().st_size > 0
    assert not re.search(r"https?://", text), "the page references something on the network"
    assert not re.search(r"@import|url\(", text)
    # every src/href is an embedded data URI or an anchor of the page itself
    for ref in re.findall(r'(?:src|href)\s*=\s*"([^"]*)"', text):
        assert ref.startswith(("data:", "#")), ref
    pngs = sorted(run_dir.glob("*.png"))
    assert {p.name for p in pngs} == {"overview.png", "energy.png", "fig5_force_pwm.png"}
    for p in pngs:
        b64 = base64.b64encode(p.read_bytes()).decode("ascii")
        assert f"data:image/png;base64,{b64}" in text, f"{p.name} is not embedded"
    assert text.count("<img ") == len(pngs)


def test_report_shows_summary_scenario_version_and_columns(run_dir, page):
    _, text = page
    meta = json.loads((run_dir / "metadata.json").read_text())
    summary = meta["summary"]
    assert html.escape(summary["reason"]) in text  # why the run ended
    assert "max position error" in text
    assert f"{summary['max_position_error_m']:.4g} m" in text
    assert "time at a thrust limit, per rotor" in text
    assert meta["phuav_version"] in text
    # the scenario, as TOML that reads back to the recorded scenario
    m = re.search(r'<pre class="toml">(.*?)</pre>', text, flags=re.S)
    assert m, "no scenario block"
    assert tomllib.loads(html.unescape(m.group(1))) == _drop_none(meta["scenario"])
    # the legend describes every column of the log
    legend = text.split('id="columns"', 1)[1]
    assert "no description" not in legend
    for col in ("t", "x_d", "lambda_cmd_1", "pwm_6", "force_normal", "balance_phys"):
        assert re.search(rf"[>\s]{col}[<\s,]", legend), col


def test_missing_log_names_the_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"log\.csv or metadata\.json.*phuav run"):
        write_report(tmp_path)
    assert str(tmp_path) in _message(write_report, tmp_path)
    with pytest.raises(FileNotFoundError, match="no such folder"):
        write_report(tmp_path / "nope")


def _message(fn, *args):
    try:
        fn(*args)
    except FileNotFoundError as e:
        return str(e)
    raise AssertionError("no error")


def test_to_toml_reads_back():
    data = {
        "name": 'a "quoted"\tname\nwith a line break \\ and ü',
        "n": 3,
        "x": -2.5e-7,
        "big": 1e20,
        "flag": True,
        "empty": [],
        "unset": None,
        "list": [1.0, 2.0],
        "dotted.key": "needs quotes",
        "frames": [{"t": 0.0, "p": [1, 2], "opt": None}, {"t": 1.0, "q": {"a": False}}],
        "outer": {"inner": {"deep": "yes"}, "nothing": None},
        "table": {},
    }
    text = to_toml(data)
    assert "# unset: not set" in text
    assert tomllib.loads(text) == _drop_none(data)


# ------------------------------------------------------------------ in a browser
def _chromium(url, profile, *extra):
    """Chromium's dumped DOM and its log (stderr) for a page."""
    args = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-dev-shm-usage",
        f"--user-data-dir={profile}",
        "--virtual-time-budget=5000",
        "--enable-logging=stderr",
        "--v=0",
        *extra,
        "--dump-dom",
        url,
    ]
    env = dict(os.environ, HOME=str(profile))
    try:
        proc = subprocess.run(
            args, capture_output=True, text=True, timeout=120, env=env, stdin=subprocess.DEVNULL
        )
    except subprocess.TimeoutExpired:
        pytest.fail("headless Chromium did not finish within 120 s")
    body = re.search(r"<body([^>]*)>", proc.stdout)
    assert body, f"Chromium dumped no page (exit {proc.returncode}):\n{proc.stderr[-2000:]}"
    attrs = dict(re.findall(r'([\w-]+)="([^"]*)"', body.group(1)))
    return {k: html.unescape(v) for k, v in attrs.items()}, proc.stderr


@needs_chromium
def test_report_renders_in_chromium(run_dir, page, tmp_path):
    path, _ = page
    attrs, log = _chromium(path.as_uri(), tmp_path / "profile")
    n = len(list(run_dir.glob("*.png")))
    assert attrs.get("data-images-ok") == f"{n}/{n}", attrs
    assert json.loads(attrs.get("data-errors", "null")) == [], attrs
    assert "Uncaught" not in log, log


@needs_chromium
def test_chromium_check_catches_a_broken_page(page, tmp_path):
    """The in-page record does see a broken image and a script error."""
    _, text = page
    broken = text.replace(
        "<footer>",
        '<img src="data:image/png;base64,AAAA" alt="broken"><script>no_such_fn()</script><footer>',
    )
    p = tmp_path / "broken.html"
    p.write_text(broken, encoding="utf-8")
    attrs, log = _chromium(p.as_uri(), tmp_path / "profile")
    ok, total = map(int, attrs["data-images-ok"].split("/"))
    assert total == ok + 1
    errors = json.loads(attrs["data-errors"])
    assert any("no_such_fn" in e for e in errors) and "failed to load img" in errors
    assert "Uncaught" in log


# ------------------------------------------------------------------ animation
def test_animate_writes_a_gif(tmp_path):
    from PIL import Image

    res = phuav.simulate(phuav.scenario("wall-push", duration=2.0), quiet_warnings=True)
    p = animate(res, tmp_path / "animation.gif", max_frames=5, dpi=50)
    assert p.stat().st_size > 0
    with Image.open(p) as im:
        assert im.format == "GIF"
        assert 1 < im.n_frames <= 5
    with pytest.raises(ValueError, match="gif or an .mp4"):
        animate(res, tmp_path / "animation.avi")
    with pytest.raises(ValueError, match="out of range"):
        animate(res, tmp_path / "animation.gif", vehicle=3)
