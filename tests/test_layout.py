"""The package's layers import only downwards, so that each can be read (and used) alone.

From low to high: ``phuav._jit`` (and the other private modules at the top of
the package) < ``lie`` < ``model`` < ``control`` < ``sim`` < ``bridges`` < ``app``
(with the public short-name modules at the top, :data:`TOP_LEVEL`).  A module
may import from its own layer and from lower ones at module level, never from
a higher one.  An upward import inside a function (run on use, not on import)
is allowed only when it is listed below with its reason; keep that list short.

Each module's imports are read with :mod:`ast` (nothing is imported), including
those in class bodies and in ``try``/``if`` blocks at module level, except
``if TYPE_CHECKING:`` blocks, which never run.
"""

import ast
from pathlib import Path

import phuav

ROOT = Path(phuav.__file__).parent
#: The layers, from low to high; a private module at the package's top (``phuav._jit``,
#: ``phuav._layout``...) and the package itself belong to the lowest, "_jit".
LAYERS = ("_jit", "lie", "model", "control", "sim", "bridges", "app")
#: Public modules at the package's top: short names users import (``import
#: phuav.gym``, ``import phuav.px4``), in the top layer (they may load anything).
TOP_LEVEL = {"phuav.gym": "registers the Gymnasium environments of the built-in scenarios",
             "phuav.px4": "is phuav.bridges.px4 under its short name"}  # fmt: skip

#: Upward imports inside functions, (importing module, imported module): reason.
FUNCTION_LEVEL_ALLOWED = {
    ("phuav.sim.results", "phuav.app.plotting"): (
        "Result.plot() draws with the application's figures, imported on use (matplotlib)"
    ),
}

#: Upward imports at module level that are about to go, (importing, imported): reason.
#: Not checked for staleness: they disappear when the work they name lands.
TRANSITIONAL: dict = {}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _layer(module: str) -> int:
    """Index in LAYERS of a phuav module (``phuav.lie.se3`` -> 1)."""
    if module in TOP_LEVEL:
        return len(LAYERS) - 1
    parts = module.split(".")
    if len(parts) == 1 or (len(parts) == 2 and parts[1].startswith("_")):
        return 0  # the package itself, phuav._jit, phuav._layout ...
    return LAYERS.index(parts[1])


def _targets(node, module: str, is_package: bool) -> list[str]:
    """The phuav modules an import statement loads."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == "phuav"]
    if node.level:  # relative: resolve against this module's package
        base = module.split(".")
        base = base[: len(base) - node.level + (1 if is_package else 0)]
        name = ".".join(base + ([node.module] if node.module else []))
    else:
        name = node.module or ""
    if name.split(".")[0] != "phuav":
        return []
    if name == "phuav":  # from phuav import se3, Simulator, model ...
        lazy = getattr(phuav, "_LAZY", {})
        out = []
        for a in node.names:
            if a.name in LAYERS:
                out.append(f"phuav.{a.name}")
            elif a.name in lazy:
                out.append("phuav" + lazy[a.name])
            else:
                out.append("phuav")
        return out
    return [name]


def _is_type_checking(test) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _visit(node, module: str, is_package: bool, in_function: bool, out: list) -> None:
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.If) and _is_type_checking(child.test):
            for stmt in child.orelse:  # the else branch does run
                _visit(stmt, module, is_package, in_function, out)
            continue
        inner = in_function or isinstance(
            child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)
        )
        if isinstance(child, (ast.Import, ast.ImportFrom)):
            for target in _targets(child, module, is_package):
                out.append((module, child.lineno, target, inner))
        _visit(child, module, is_package, inner, out)


def _imports():
    """(module, line, imported module, inside a function) for every phuav import."""
    out = []
    for path in sorted(ROOT.rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        _visit(tree, _module_name(path), path.name == "__init__.py", False, out)
    return out


def _upward(in_function: bool):
    return [
        (m, line, t) for m, line, t, f in _imports() if f == in_function and _layer(t) > _layer(m)
    ]


def _describe(found) -> str:
    return "\n".join(
        f"  {m}:{line} imports {t} ({LAYERS[_layer(m)]} < {LAYERS[_layer(t)]})"
        for m, line, t in found
    )


def test_every_module_belongs_to_a_layer():
    for path in sorted(ROOT.rglob("*.py")):
        module = _module_name(path)
        parts = module.split(".")
        top = module in TOP_LEVEL or (len(parts) == 2 and parts[1][0] == "_")
        assert len(parts) == 1 or parts[1] in LAYERS or top, (
            f"{module} is in no layer: put it in a subpackage of {LAYERS[1:]} (or make it a "
            "private module at the package's top, in the lowest layer)"
        )


def test_no_module_imports_a_higher_layer_at_module_level():
    bad = [(m, line, t) for m, line, t in _upward(False) if (m, t) not in TRANSITIONAL]
    assert not bad, "upward imports at module level:\n" + _describe(bad)


def test_upward_imports_inside_functions_are_the_listed_ones():
    bad = [(m, line, t) for m, line, t in _upward(True) if (m, t) not in FUNCTION_LEVEL_ALLOWED]
    assert not bad, (
        "upward imports inside functions (avoid them, or list them in "
        "FUNCTION_LEVEL_ALLOWED with a reason):\n" + _describe(bad)
    )


def test_the_allow_list_has_no_stale_entry():
    found = {(m, t) for m, _, t in _upward(True)}
    stale = sorted(set(FUNCTION_LEVEL_ALLOWED) - found)
    assert not stale, f"FUNCTION_LEVEL_ALLOWED lists imports that are gone: {stale}"


def test_the_checker_sees_imports_where_they_are():
    # a sanity check of the reader itself, on modules whose imports are known
    imports = {(m, t, f) for m, _, t, f in _imports()}
    assert ("phuav.control.limits", "phuav.model.vehicle", False) in imports
    assert ("phuav.app.schema", "phuav.sim.simulator", True) in imports  # inside build()
    assert not any(m == "phuav" and not f for m, _, t, f in _imports())  # TYPE_CHECKING only
    assert _layer("phuav._jit") < _layer("phuav.lie.se3") < _layer("phuav.app.cli")
