"""Results written whole or not at all ([4/6] item 3): metadata.json names the
files it belongs to; a write that fails half-way leaves the previous run intact
or no metadata at all; the report refuses files that do not belong together."""

from __future__ import annotations

import json
import os

import pytest

import phuav
from phuav.app.report import write_report
from phuav.sim import results as R
from test_cli import cli


@pytest.fixture(scope="module")
def two_runs():
    a = phuav.simulate(phuav.scenario("free-flight", duration=0.5), quiet_warnings=True)
    # the same length, another vehicle mass: a log of the same shape, other numbers
    b = phuav.simulate(phuav.scenario("free-flight", ["vehicle.mass=1.8"], duration=0.5),
                       quiet_warnings=True)  # fmt: skip
    return a, b


def _leftovers(d):
    return [p.name for p in d.iterdir() if p.name.startswith(".partial-")]


def test_metadata_names_its_files_and_the_report_checks_them(two_runs, tmp_path):
    a, b = two_runs
    a.save(tmp_path / "a", parquet=True)
    b.save(tmp_path / "b")
    meta = json.loads((tmp_path / "a" / "metadata.json").read_text())
    assert sorted(meta["files"]) == ["log.csv", "log.parquet"]
    assert meta["files"]["log.csv"]["bytes"] == (tmp_path / "a" / "log.csv").stat().st_size
    write_report(tmp_path / "a")
    a.save(tmp_path / "a")  # again without parquet: the old log.parquet must not stay behind
    assert not (tmp_path / "a" / "log.parquet").exists()
    # another run's log copied in: same size class, different bytes
    (tmp_path / "a" / "log.csv").write_bytes((tmp_path / "b" / "log.csv").read_bytes())
    with pytest.raises(ValueError, match="log.csv does not belong to this metadata.json"):
        write_report(tmp_path / "a")
    r = cli("report", str(tmp_path / "a"))
    assert r.returncode == 2 and "does not belong" in r.stderr and "Traceback" not in r.stderr


def test_a_write_that_fails_half_way_keeps_the_previous_run(two_runs, tmp_path, monkeypatch):
    a, b = two_runs
    d = tmp_path / "run"
    a.save(d)
    before = {p.name: p.read_bytes() for p in d.iterdir()}
    import pyarrow.csv as pacsv

    real = pacsv.write_csv

    def half(table, path, *args, **kw):
        real(table, path, *args, **kw)
        with open(path, "r+b") as f:
            f.truncate(os.path.getsize(path) // 2)  # a full disk, say
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pacsv, "write_csv", half)
    with pytest.raises(OSError, match="No space left"):
        b.save(d)
    assert {p.name: p.read_bytes() for p in d.iterdir()} == before  # run a, untouched
    assert _leftovers(d) == []
    write_report(d)  # and still a valid run


def test_a_failure_while_renaming_leaves_no_metadata(two_runs, tmp_path, monkeypatch):
    """Past the point of no return (the old metadata.json removed), a failure leaves
    a folder the report refuses rather than a new log beside old metadata."""
    a, b = two_runs
    d = tmp_path / "run"
    a.save(d)
    real = os.replace
    calls = []

    def fail_second(src, dst):
        calls.append(dst)
        if len(calls) == 1:
            real(src, dst)
            return
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(R.os, "replace", fail_second)
    with pytest.raises(OSError):
        b.save(d, parquet=True)  # log.csv moves in, log.parquet fails
    assert not (d / "metadata.json").exists()
    assert _leftovers(d) == []
    with pytest.raises(FileNotFoundError, match="no metadata.json"):
        write_report(d)


def test_out_problems_are_found_before_the_run(tmp_path):
    (tmp_path / "f").write_text("not a folder")
    r = cli("run", "free-flight", "--out", str(tmp_path / "f"))
    assert r.returncode == 2
    assert "--out" in r.stderr and "is a file, not a folder" in r.stderr
    assert "finished" not in r.stdout  # refused before simulating
