"""The command line and scenario files, as a user meets them.

Tolerances: the log's formats (CSV, Parquet, MAT) store every float exactly,
so they are compared by exact equality; the clock is k × 10 ms, to round-off;
a diverging run's end time is a specification (it stops early), not an
accuracy."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import phuav
from phuav.app.schema import ScenarioError, builtin_names, builtin_text, load_scenario

PHUAV = [sys.executable, "-m", "phuav.app.cli"]
REQUIRED = ["t", "x", "y", "z", "roll", "pitch", "yaw", "energy", "force_normal"]
REQUIRED += [f"lambda_{k}" for k in range(1, 7)] + [f"pwm_{k}" for k in range(1, 7)]


def cli(*args, cwd=None):
    return subprocess.run([*PHUAV, *args], capture_output=True, text=True, cwd=cwd, timeout=600)


def test_builtin_scenarios_are_listed_and_valid():
    names = builtin_names()
    assert {"free-flight", "wall-push", "tilted-hover"} <= set(names)
    out = cli("list")
    assert out.returncode == 0
    for n in names:
        assert n in out.stdout
        load_scenario(n)  # every shipped file validates


def test_show_prints_a_file_that_loads_back(tmp_path):
    out = cli("show", "wall-push")
    assert out.returncode == 0
    p = tmp_path / "mine.toml"
    p.write_text(out.stdout)
    assert load_scenario(p) == load_scenario("wall-push")
    assert out.stdout == builtin_text("wall-push")


def test_run_writes_log_metadata_and_plots(tmp_path):
    out = cli("run", "free-flight", "--duration", "2", "--out", str(tmp_path), "--parquet", "--mat")
    assert out.returncode == 0, out.stderr
    df = pd.read_csv(tmp_path / "log.csv")
    assert set(REQUIRED) <= set(df.columns)
    assert df["t"].iloc[-1] == pytest.approx(2.0, rel=1e-12)  # k × 10 ms: round-off
    meta = json.loads((tmp_path / "metadata.json").read_text())
    assert meta["phuav_version"] == phuav.__version__
    assert meta["scenario"]["name"] == "free-flight"
    assert meta["seed"] == 0
    for f in ["overview.png", "energy.png", "log.parquet", "log.mat"]:
        assert (tmp_path / f).stat().st_size > 0
    pq = pd.read_parquet(tmp_path / "log.parquet")
    # every float written exactly (README), in each format: observed bit-identical
    np.testing.assert_array_equal(pq["x"], df["x"])
    from scipy.io import loadmat

    m = loadmat(tmp_path / "log.mat")
    np.testing.assert_array_equal(m["energy"].ravel(), pq["energy"])


def test_same_seed_same_files_byte_for_byte(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        r = cli("run", "wall-push", "--duration", "1.5", "--no-plots", "--out", str(d))
        assert r.returncode == 0, r.stderr
    assert (a / "log.csv").read_bytes() == (b / "log.csv").read_bytes()


def test_set_overrides_a_field(tmp_path):
    r = cli(
        "run",
        "free-flight",
        "--duration",
        "1",
        "--no-plots",
        "--out",
        str(tmp_path),
        "--set",
        "controller.K_t=[20,20,20]",
        "--set",
        "vehicle.mass=1.8",
    )
    assert r.returncode == 0, r.stderr
    meta = json.loads((tmp_path / "metadata.json").read_text())
    assert meta["scenario"]["controller"]["K_t"] == [20.0, 20.0, 20.0]
    assert meta["scenario"]["vehicle"]["mass"] == 1.8


@pytest.mark.parametrize(
    "args, needle",
    [
        (["run", "free-flight", "--set", "controller.K_dd=[1,2,3]"], "did you mean 'K_d'"),
        (["run", "free-fligt"], "did you mean 'free-flight'"),
        (["run", "nowhere/missing.toml"], "not found"),
        (["run", "free-flight", "--set", "controller.K_t=[1,2]"], "controller.K_t must have 3"),
        (["run", "free-flight", "--set", "controller.K_o=[1,-1,1]"], "eigenvalue -1"),
        (["run", "free-flight", "--set", "vehicle.mass=-2"], "vehicle.mass"),
        (["run", "free-flight", "--set", "duration"], "field.path=value"),
    ],
)
def test_user_errors_are_one_clear_line(args, needle, tmp_path):
    r = cli(*args, "--out", str(tmp_path)) if args[0] == "run" else cli(*args)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.strip().splitlines() if not ln.startswith("phuav: warning")]
    assert len(lines) == 1, r.stderr
    assert needle in lines[0]
    assert "Traceback" not in r.stderr


def test_debug_shows_the_traceback(tmp_path):
    r = cli("--debug", "run", "free-flight", "--set", "controller.K_dd=1", "--out", str(tmp_path))
    assert r.returncode != 0
    assert "Traceback" in r.stderr


def test_a_diverging_run_exits_non_zero_and_keeps_its_log(tmp_path):
    # negative damping cannot be set (K_d must be PD), but a wildly wrong mass
    # estimate (30 kg) with an almost-zero position spring climbs at full thrust
    # forever: the run ends when it leaves the bounded region, and says so
    toml = builtin_text("free-flight").replace("[controller]", "[controller]\nmass = 30.0")
    toml = toml.replace("K_t = [12.0, 12.0, 12.0]", "K_t = [0.001, 0.001, 0.001]")
    p = tmp_path / "bad.toml"
    p.write_text(toml)
    r = cli("run", str(p), "--duration", "400", "--no-plots", "--out", str(tmp_path / "o"))
    assert r.returncode == 3, r.stdout + r.stderr
    assert "diverged" in r.stdout
    df = pd.read_csv(tmp_path / "o" / "log.csv")
    assert df["t"].iloc[-1] < 400.0  # a spec: it stops early (observed at 26.4 s)


def test_limits_command_prints_the_limits():
    r = cli("limits")
    assert r.returncode == 0
    assert "roll" in r.stdout.lower() and "push" in r.stdout.lower()


def test_api_mirrors_the_cli(tmp_path):
    sc = phuav.scenario("free-flight", duration=1.0, controller__K_t=[15, 15, 15])
    assert sc.controller.K_t == [15.0, 15.0, 15.0]
    res = phuav.simulate(sc, quiet_warnings=True)
    df = res.to_pandas()
    assert set(REQUIRED) <= set(df.columns)
    fig = res.plot()
    assert len(fig.axes) >= 4
    res.save(tmp_path)
    meta = json.loads((tmp_path / "metadata.json").read_text())
    assert meta["scenario"]["controller"]["K_t"] == [15.0, 15.0, 15.0]
    with pytest.raises(ScenarioError, match="unknown key 'K_dd' in controller; did you mean 'K_d'"):
        phuav.scenario("free-flight", {"controller.K_dd": [1, 2, 3]})


def test_scenario_errors_name_the_field():
    with pytest.raises(ScenarioError, match="timing.physics_dt"):
        load_scenario("free-flight", {"timing.physics_dt": -1.0})
    with pytest.raises(
        ScenarioError, match="unknown key 'wal' in environment; did you mean 'wall'"
    ):
        load_scenario("free-flight", {"environment.wal": {}})
    with pytest.raises(ScenarioError, match="K_d must be positive definite"):
        load_scenario("free-flight", {"controller.K_d": [1, 1, 1, 1, 1, -1]})


def test_every_field_is_documented():
    from pydantic import BaseModel

    from phuav.app.schema import Scenario

    def walk(model, path=""):
        for name, f in model.model_fields.items():
            ann = f.annotation
            sub = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
            for a in getattr(ann, "__args__", ()) or ():
                if isinstance(a, type) and issubclass(a, BaseModel):
                    sub = a
            if sub is not None:
                yield from walk(sub, f"{path}{name}.")
            else:
                yield f"{path}{name}", f.description

    missing = [p for p, d in walk(Scenario) if not d]
    assert not missing, f"fields without a description (unit): {missing}"


def test_readme_opens_with_the_two_commands():
    text = (Path(__file__).parents[1] / "README.md").read_text()
    head = text.split("```")[1]
    assert "make run" in head and "make test" in head
