"""Every script in examples/ runs to completion.

Each ``examples/*.py`` (found by glob, so a new example is picked up without
editing this file; ``_check.py`` is their helper, not an example) is run in a
fresh interpreter with ``--out`` pointing into ``tmp_path``; it must exit with
status 0 and write something there.  The examples check their own claims
(energy balances closing, predictions met) with ``_check.check``, which raises
whatever Python's flags, so exit 0 means those held too; each also runs under
``python -O`` (which strips ``assert``) to keep it so.  Each takes a few seconds once
numba's kernels are in the on-disk cache; the timeout allows for compiling
them first.  Where the README quotes an example's output (QUOTED), the example
must print it, digit for digit (timings apart).
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = sorted(
    p
    for p in (Path(__file__).resolve().parent.parent / "examples").glob("*.py")
    if not p.name.startswith("_")
)
TIMEOUT_S = 300
README = (Path(__file__).resolve().parent.parent / "README.md").read_text()
#: examples whose output the README quotes: the text just before the quoted block.
#: Every line of the block must be in what the example prints, except the ones that
#: time it (throughput, the version line above it), which vary from run to run.
QUOTED = {
    "compiled_controller": "Running the example (`python examples/compiled_controller.py",
    "gym_policies": "`examples/gym_policies.py` runs it",
}


def _quoted_block(after: str) -> list[str]:
    i = README.index("```", README.index(after))
    start = README.index("\n", i) + 1
    lines = README[start : README.index("```", start)].strip("\n").splitlines()
    return [x for x in lines if "steps/s" not in x and not x.startswith("phuav 0.")]


def test_there_are_examples():
    assert EXAMPLES, "no examples/*.py found"


def test_no_example_checks_with_a_bare_assert():
    for p in EXAMPLES:
        assert "assert " not in p.read_text(), f"{p.name}: use check() (python -O drops assert)"


@pytest.mark.parametrize("optimize", [False, True], ids=["plain", "-O"])
@pytest.mark.parametrize("script", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs(script, tmp_path, optimize):
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, *(["-O"] if optimize else []), str(script), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        env=env,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, (
        f"{script.name} exited with {proc.returncode}\n"
        f"--- stdout ---\n{proc.stdout[-4000:]}\n--- stderr ---\n{proc.stderr[-4000:]}"
    )
    assert any(tmp_path.iterdir()), f"{script.name} wrote nothing into --out"
    if script.stem in QUOTED:  # the README shows what it prints: digit for digit
        printed = proc.stdout.splitlines()
        for line in _quoted_block(QUOTED[script.stem]):
            assert line in printed, f"the README quotes {line!r}; {script.name} printed:\n" + (
                proc.stdout
            )
