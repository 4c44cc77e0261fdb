"""The mutation score's short form in CI (issue [4b/6] item 3): ``tools/mutate.py
--quick`` applies five equation-level mutations, one each in the allocation, the
controller, the rigid body, the environment and the energy account, to copies of
the code, and each must be killed by its one fast test (the full list, ``make
mutate``, takes ~20 min: every mutant recompiles the closed loop).  Also: every
entry of the full list still matches the code, so the list cannot drift out of
date unnoticed as the code moves."""

import importlib.util
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _tool():
    spec = importlib.util.spec_from_file_location("mutate", ROOT / "tools" / "mutate.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["mutate"] = mod  # its dataclass looks its module up there
    spec.loader.exec_module(mod)
    return mod


def test_every_mutation_still_matches_the_code():
    mut = _tool()
    assert len(mut.MUTATIONS) >= 30
    assert len({m.name for m in mut.MUTATIONS}) == len(mut.MUTATIONS)
    for m in mut.MUTATIONS:
        mut._source(ROOT, m)  # SystemExit, naming the entry, if its text moved
        assert m.new != m.old, m.name
    n = len(mut.MUTATIONS)
    readme = (ROOT / "README.md").read_text()
    assert f"`python tools/mutate.py --list`\nshows the {n} there are now" in readme
    quick = [m for m in mut.MUTATIONS if m.name in mut.QUICK]
    assert len(quick) == 5 and all(m.quick for m in quick)
    assert len({m.path.split("/")[0] + m.path for m in quick}) >= 4  # spread over modules


def test_the_five_quick_mutants_are_killed():
    p = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "mutate.py"), "--quick", "--timeout", "300"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    out = p.stdout + p.stderr
    assert p.returncode == 0, out
    assert "kill score: 5/5 non-equivalent mutants killed" in out, out
    lines = [x for x in out.splitlines() if x.startswith("[")]
    assert len(lines) == 5 and all(" killed " in x for x in lines), out
