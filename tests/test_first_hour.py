"""A newcomer's first runs ([5/6], items 3, 4, 6, 7): where a run goes, what it
says once, what its summary means, and where it came from.

Tolerances: the settling time is the README's "about 17 s" for a noise-free,
deterministic run (observed 17.35 s), within a window of ±0.7 s; the
warm wall-clock bound is a specification (the compile is not in it), not an
accuracy; counts and sizes only check that something was written."""

from __future__ import annotations

import html
import json
import math
import os
from pathlib import Path

from test_cli import cli

ASSUMPTION = "phuav: warning: Assumption 1 fails"


def test_the_ideal_run_has_its_own_default_folder(tmp_path):
    r = cli("run", "free-flight", "--ideal", "--duration", "0.2", "--no-plots", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / "free-flight-ideal" / "log.csv").is_file()
    assert not (tmp_path / "out" / "free-flight").exists()


def test_a_replaced_run_is_announced(tmp_path):
    args = ("run", "free-flight", "--duration", "0.2", "--no-plots", "--out", "o")
    first = cli(*args, cwd=tmp_path)
    second = cli(*args, cwd=tmp_path)
    assert "replacing" not in first.stderr
    assert "phuav: note: replacing the run in o (free-flight, seed 0" in second.stderr


def test_warnings_once_per_run_silenced_by_quiet_and_kept_in_metadata(tmp_path):
    loud = cli("run", "wall-push", "--duration", "0.2", "--no-plots", "--out", "a", cwd=tmp_path)
    quiet = cli("run", "wall-push", "--duration", "0.2", "--no-plots", "--quiet", "--out", "b",
                cwd=tmp_path)  # fmt: skip
    assert loud.stderr.count(ASSUMPTION) == 1
    assert ASSUMPTION not in quiet.stderr
    meta = json.loads((tmp_path / "b" / "metadata.json").read_text())
    assert len(meta["warnings"]) == 1 and meta["warnings"][0].startswith("Assumption 1 fails")


def test_settling_counts_from_the_last_set_point_move(tmp_path):
    """wall-push's set-point moves until t = 115 s: a 30 s run cannot have settled,
    and the summary says so instead of "0.00 s"; free flight's fixed set-point
    counts from t = 0."""
    r = cli("run", "wall-push", "--duration", "30", "--no-plots", "--out", "w", cwd=tmp_path)
    assert "does not apply: the set-point moves until" in r.stdout  # (the table wraps the rest)
    s = json.loads((tmp_path / "w" / "metadata.json").read_text())["summary"]
    assert math.isnan(s["settling_time_s"]) and s["settling_from_s"] == 115.0
    r = cli("run", "free-flight", "--no-plots", "--out", "f", cwd=tmp_path)
    s = json.loads((tmp_path / "f" / "metadata.json").read_text())["summary"]
    # counted from t = 0: README "settle in about 17 s"; observed 17.35 s (free flight
    # has no noise: deterministic)
    assert s["settling_from_s"] == 0.0 and 16.5 < s["settling_time_s"] < 18.0
    assert "after the last set-point move" not in r.stdout


def test_contact_rows_only_with_a_wall(tmp_path):
    ff = cli("run", "free-flight", "--duration", "0.2", "--no-plots", "--out", "f", cwd=tmp_path)
    wp = cli("run", "wall-push", "--duration", "0.2", "--no-plots", "--out", "w", cwd=tmp_path)
    assert "max contact force" not in ff.stdout and "max normal force" not in ff.stdout
    assert "max contact force" in wp.stdout


def test_metadata_says_where_the_run_came_from(tmp_path):
    r = cli("run", "free-flight", "--duration", "0.2", "--no-plots", "--out", "f", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    p = json.loads((tmp_path / "f" / "metadata.json").read_text())["provenance"]
    for key in ("phuav_version", "git_commit", "git_dirty", "python", "numpy", "numba",
                "platform", "cpu", "command", "created", "numba_cache"):  # fmt: skip
        assert key in p, key
    import llvmlite.binding as ll  # the target numba compiles for, asked of LLVM itself

    target = os.environ.get("NUMBA_CPU_NAME") or ll.get_host_cpu_name()
    assert p["cpu"]["numba_target"] == target and p["cpu"]["model"]
    info = Path("/proc/cpuinfo")  # the kernel's own list of the CPU's features (Linux)
    if info.exists():
        lines = info.read_text().splitlines()
        flags = next(ln for ln in lines if ln.startswith(("flags", "Features")))
        for f in ("avx2", "fma", "avx512f"):
            assert (f in p["cpu"]["simd"].split()) == (f in flags.split()), f
    assert p["command"][1:4] == ["run", "free-flight", "--duration"]
    assert p["created"].endswith("+00:00")  # UTC
    assert p["numba_cache"]["compiled_kernels"] > 0  # this run compiled or loaded them


def test_a_host_llvm_cannot_describe_does_not_fail_the_run(monkeypatch):
    """llvmlite's get_host_cpu_features raises RuntimeError where LLVM cannot read
    the features (its docstring); the provenance then says so, and nothing fails."""
    import llvmlite.binding as ll

    from phuav.sim.results import provenance

    def unsupported():
        raise RuntimeError("failed to get host cpu features")

    monkeypatch.setattr(ll, "get_host_cpu_features", unsupported)
    cpu = provenance()["cpu"]
    assert cpu["simd"] == "" and cpu["numba_target"] and cpu["model"]


def test_the_report_shows_the_warnings_and_the_provenance(tmp_path):
    r = cli("run", "free-flight", "--duration", "0.2", "--no-plots", "--quiet", "--out", "f",
            cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    r = cli("report", "f", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    page = (tmp_path / "f" / "report.html").read_text()
    assert "<h2>Warnings</h2>" in page and "Assumption 1 fails" in page
    assert "<h2>Provenance</h2>" in page and "created (UTC)" in page
    cpu = json.loads((tmp_path / "f" / "metadata.json").read_text())["provenance"]["cpu"]
    row = f'<th>cpu (numba&#x27;s target)</th><td class="num">{html.escape(cpu["model"])} ('
    assert row in page


def test_the_animation_is_announced_and_named(tmp_path):
    r = cli("run", "wall-push", "--duration", "0.5", "--no-plots", "--animate", "--out", "a",
            cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "phuav: rendering a/animation.gif" in r.stderr
    assert "animation.gif" in r.stdout.strip().splitlines()[-1]
    assert (tmp_path / "a" / "animation.gif").stat().st_size > 0


def _a_cold_cache(root: Path) -> Path:
    """A numba cache under ``root`` (the NUMBA_CACHE_DIR to give a run) that phuav
    counts as cold: a copy of this process's warm one with the loop's driver
    (``_run_block``) and all but the 19 largest of the other kernels taken out
    (the CLI's test is "fewer than WARM_KERNELS = 20"), so that a run recompiles
    the driver and the small kernels (seconds) instead of the whole loop from an
    empty cache (~1 min; the fresh-clone check and CI's first compile do that).
    Without a writable cache in this process: an empty one."""
    import shutil

    import phuav
    import phuav._jit as jit

    if jit.CACHE_DIR is None:
        return root
    phuav.simulate(phuav.scenario("free-flight", duration=0.02), quiet_warnings=True)  # warm
    src = Path(jit.CACHE_DIR)
    dst = root / ("phuav-" + src.name.removeprefix("phuav-"))  # the folder phuav keys
    shutil.copytree(src, dst)
    index = list(dst.rglob("*.nbi"))
    driver = [p for p in index if p.name.startswith("loop._run_block-")]
    assert driver, sorted(p.name for p in index)  # the copy has the loop, and its name
    size = {p: sum(q.stat().st_size for q in p.parent.glob(p.name[: -len(".nbi")] + ".*"))
            for p in index}  # fmt: skip
    kept = sorted((p for p in index if p not in driver), key=size.get, reverse=True)[:19]
    for p in index:
        if p not in kept:
            for q in p.parent.glob(p.name[: -len(".nbi")] + ".*"):
                q.unlink()
    return root


def test_first_use_says_it_compiles_and_keeps_it_out_of_the_run_time(tmp_path):
    """With a cold numba cache the run announces the compile, times it apart,
    and its own wall-clock is the warm one (item 1)."""
    import subprocess

    from test_cli import PHUAV

    cache = _a_cold_cache(tmp_path / "cache")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    r = subprocess.run([*PHUAV, "run", "free-flight", "--duration", "0.1", "--no-plots",
                        "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, env=env, timeout=900)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "phuav: compiling phuav's kernels, once per install" in r.stderr
    assert "not counted in the run's wall-clock" in r.stderr
    wall = float(r.stdout.split("wall-clock")[1].split("│")[1].split()[0])
    # a spec, not an accuracy: the compile is not in it; the warm 0.1 s run
    # takes well under a second (observed "0.0"), 5 s allows a loaded VM
    assert wall < 5.0
    d = subprocess.run([*PHUAV, "doctor"], capture_output=True, text=True, env=env, timeout=300)
    assert d.returncode == 0, d.stderr
    for line in ("numba cache: " + str(cache), "warm", "numba threads:", "Chromium"):
        assert line in d.stdout, line
    assert "cold" not in d.stdout.split("numba cache:")[1].splitlines()[0]  # it compiled


def test_a_users_numba_cache_dir_is_still_keyed_by_the_source(tmp_path):
    """numba's own cache misses an edit to a kernel another module calls (stale
    code, or a crash): in the user's NUMBA_CACHE_DIR phuav keys its subfolder by
    the hash of its sources, as it does in ~/.cache/phuav/numba."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "c"))
    code = "import phuav._jit as j, numba; print(j.CACHE_DIR); print(numba.config.CACHE_DIR)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    ours, numbas = r.stdout.split()
    assert ours == numbas and ours.startswith(str(tmp_path / "c" / "phuav-"))
    assert len(ours.rsplit("phuav-", 1)[1]) == 16  # the source hash
