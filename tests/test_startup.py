"""Start-up cost: what ``import phuav`` and the command line load, and when.

Each check runs in a fresh interpreter and looks at ``sys.modules`` (never at
a wall-clock time): the heavy libraries must be imported by the commands that
need them, not up front.

One numerical check (test_compiled_linear_algebra_works_without_scipy_linalg): the
compiled product of small integers must be exact, the compiled inverse equal to
numpy's to 1e-15 (≈ 5 ulp of its 0.6; observed bit-equal: the same LAPACK routines).
"""

import json
import subprocess
import sys

import pytest

HEAVY = ["numba", "pandas", "pyarrow", "matplotlib", "pydantic", "rich", "scipy", "numpy"]


def loaded_after(code: str, modules=HEAVY) -> dict:
    """Run ``code`` in a fresh interpreter; which of ``modules`` it imported."""
    probe = (
        f"{code}\nimport json, sys\nprint(json.dumps({{m: m in sys.modules for m in {modules!r}}}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=600, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("code", ["import phuav", "import phuav.app.cli", "import phuav.app.api"])
def test_importing_the_package_and_cli_loads_no_heavy_library(code):
    loaded = loaded_after(code)
    assert not any(loaded.values()), {m for m, v in loaded.items() if v}


def test_building_the_parser_loads_no_heavy_library():
    loaded = loaded_after("import phuav.app.cli as c; c._parser(sweep=False)")
    assert not any(loaded.values()), {m for m, v in loaded.items() if v}
    # the arguments of `phuav sweep` need numpy (phuav.app.sweep), not the schema
    loaded = loaded_after("import phuav.app.cli as c; c._parser()")
    assert not any(v for m, v in loaded.items() if m != "numpy")


def test_the_parser_without_sweep_arguments_prints_the_same_help():
    from phuav.app.cli import _parser

    assert _parser(sweep=False).format_help() == _parser().format_help()


def test_public_names_are_still_there():
    import phuav

    for name in phuav.__all__:
        assert getattr(phuav, name) is not None, name
    assert set(phuav.__all__) <= set(dir(phuav))
    from phuav import Simulator, se3
    from phuav.sim.simulator import Simulator as S

    assert Simulator is S and se3.exp is phuav.lie.se3.exp
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        phuav.nope  # noqa: B018


def test_gufuncs_are_built_on_first_use_and_scipy_linalg_is_not_imported():
    code = (
        "import sys, numpy as np\n"
        "from phuav import se3\n"
        "assert se3._g_exp._gufunc is None and se3._g_log._gufunc is None\n"
        "H = se3.exp(np.array([0.1, 0.2, 0.3, 1.0, 2.0, 3.0]))\n"
        "assert se3._g_exp._gufunc is not None and se3._g_log._gufunc is None\n"
        "assert 'scipy.linalg' not in sys.modules\n"
        "assert 'scipy.linalg.cython_blas' in sys.modules\n"
        "assert 'numpy.f2py' not in sys.modules and 'pandas' not in sys.modules\n"
        "import scipy.linalg\n"
        "assert scipy.linalg.cython_blas is sys.modules['scipy.linalg.cython_blas']\n"
        "assert scipy.linalg.cython_lapack is sys.modules['scipy.linalg.cython_lapack']\n"
    )
    assert loaded_after(code, ["numba"])["numba"]


def test_compiled_linear_algebra_works_without_scipy_linalg():
    code = (
        "import sys, numpy as np, numba\n"
        "import phuav._jit\n"
        "@numba.njit\n"
        "def f(a):\n"
        "    return np.dot(a, a), np.linalg.inv(a)\n"
        "a = np.array([[2.0, 1.0], [1.0, 3.0]])\n"
        "p, q = f(a)\n"
        # integer products are exact; inv: the same LAPACK getrf/getri, observed bit-equal
        "assert np.array_equal(p, a @ a)\n"
        "assert np.allclose(q, np.linalg.inv(a), rtol=0, atol=1e-15)\n"
        "assert 'scipy.linalg' not in sys.modules\n"
    )
    loaded_after(code)


def test_a_lazy_gufunc_pickles_by_reference():
    import pickle

    from phuav.lie import se3

    assert pickle.loads(pickle.dumps(se3._g_so3_exp)) is se3._g_so3_exp


def test_main_returns_to_an_in_process_caller_and_the_command_exits_with_its_status(tmp_path):
    # main() returns; console() (the `phuav` script) ends the process with the status
    code = (
        "from phuav.app.cli import main\n"
        f"rc = main(['run', 'free-flight', '--duration', '0.05', '--no-plots', "
        f"'--out', {str(tmp_path)!r}])\n"
        "print('returned', rc)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "returned 0"
    assert (tmp_path / "log.csv").stat().st_size > 0
    bad = subprocess.run(
        [sys.executable, "-m", "phuav.app.cli", "run", "no-such-scenario", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert bad.returncode == 2 and "no-such-scenario" in bad.stderr
