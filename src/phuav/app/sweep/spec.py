"""The ``--vary`` grammar: what a sweep samples, and the check of each field.

:func:`parse_vary` turns ``FIELD=SPEC`` into a :class:`Distribution` (the forms
are listed in :mod:`phuav.app.sweep`); :func:`_resolve` checks its field
against the scenario schema and fills in the field's type and the scenario's
value, before anything runs.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import re
import types
import typing
from typing import Any

import numpy as np

__all__ = ["Distribution", "parse_vary"]


def _parse_value(text: str):
    """A TOML value (see :func:`phuav.app.schema._parse_value`); the schema (pydantic)
    is imported on first use, so that ``phuav`` builds its parser quickly."""
    from phuav.app.schema import _parse_value as parse

    return parse(text)


_KINDS = ("uniform", "normal", "loguniform", "choice", "scale")
_KEY_RE = re.compile(r"^([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)(?:\[(\d+)\])?$")


@dataclasses.dataclass(frozen=True)
class Distribution:
    """What one ``--vary FIELD=SPEC`` draws.

    Attributes
    ----------
    key : the field as written, e.g. ``"vehicle.mass"`` or ``"environment.wind.mean[1]"``.
    path : the dotted field path (without the index).
    index : the entry of a vector field, or None.
    kind : ``"uniform"``, ``"normal"``, ``"loguniform"``, ``"choice"`` or ``"scale"``.
    params : (LOW, HIGH), (MEAN, STD), or the choices.
    vtype : ``"float"``, ``"int"`` or ``"other"`` (strings, booleans: choice only);
        filled in when the field is checked against the schema.
    base : the scenario's value (the vector for an indexed or scaled vector field).
    """

    key: str
    path: str
    index: int | None
    kind: str
    params: tuple
    vtype: str = "float"
    base: Any = None

    @property
    def spec(self) -> str:
        """The canonical ``FIELD=SPEC`` text (recorded in ``sweep.json``)."""
        if self.kind == "choice":
            vals = ",".join(_toml_value(v) for v in self.params)
            return f"{self.key}=choice:{vals}"
        return f"{self.key}={self.kind}:" + ":".join(repr(float(p)) for p in self.params)

    def edges(self) -> list:
        """The values (or factors) whose validity is checked before a sweep starts."""
        if self.kind == "normal":
            return [self.params[0]]
        if self.kind == "choice":
            return list(self.params)
        lo, hi = self.params
        if self.vtype == "int":
            return [int(lo), int(hi)]
        return [lo, hi] if lo != hi else [lo]

    def draw(self, rng: np.random.Generator):
        """One value (for ``scale``: the factor) from ``rng``."""
        k, p = self.kind, self.params
        if k == "choice":
            return p[int(rng.integers(len(p)))]
        if k == "normal":
            return float(rng.normal(p[0], p[1]))
        if k == "loguniform":
            return float(math.exp(rng.uniform(math.log(p[0]), math.log(p[1]))))
        if self.vtype == "int":
            return int(rng.integers(int(p[0]), int(p[1]) + 1))
        return float(rng.uniform(p[0], p[1]))

    def apply(self, value, current: dict) -> None:
        """Put the override for a drawn ``value`` into ``current`` (field path → value)."""
        if self.kind == "scale":
            if isinstance(self.base, list):
                if self.index is None:
                    current[self.path] = [b * value for b in self.base]
                    return
                value = self.base[self.index] * value
            else:
                current[self.path] = self.base * value
                return
        if self.index is None:
            current[self.path] = value
            return
        vec = list(current.get(self.path, self.base))
        vec[self.index] = value
        current[self.path] = vec


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(v)


def _number(text: str, key: str, what: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise ValueError(
            f"--vary {key}: {what} must be a number; got {text!r} "
            "(forms: LOW:HIGH, normal:MEAN:STD, loguniform:LOW:HIGH, choice:A,B,C, scale:LOW:HIGH)"
        ) from None
    if not math.isfinite(x):
        raise ValueError(f"--vary {key}: {what} must be finite; got {text!r}")
    return x


def parse_vary(text: str, spec: str | tuple | list | None = None) -> Distribution:
    """Parse one ``FIELD=SPEC`` (or a field and its spec) into a :class:`Distribution`.

    Parameters
    ----------
    text : ``"FIELD=SPEC"``, or the FIELD alone when ``spec`` is given.
    spec : ``"LOW:HIGH"``, ``"normal:MEAN:STD"``, ``"loguniform:LOW:HIGH"``,
        ``"choice:A,B,C"``, ``"scale:LOW:HIGH"``, or a tuple ``(LOW, HIGH)``
        (uniform) or a list of choices.

    Raises
    ------
    ValueError
        when the text is not one of these forms; the message shows them.
    """
    if spec is None:
        if "=" not in text:
            raise ValueError(
                f"--vary {text!r} must look like FIELD=SPEC, e.g. vehicle.mass=1.6:1.9"
            )
        key, spec = (s.strip() for s in text.split("=", 1))
    else:
        key = text.strip()
    m = _KEY_RE.match(key)
    if not m:
        raise ValueError(
            f"--vary {key!r}: a field is a dotted path like vehicle.mass or "
            "environment.wind.mean[1]"
        )
    path, index = m.group(1), (int(m.group(2)) if m.group(2) is not None else None)
    if isinstance(spec, tuple):
        if len(spec) != 2:
            raise ValueError(f"--vary {key}: a tuple spec is (LOW, HIGH); got {spec!r}")
        spec = f"{spec[0]}:{spec[1]}"
    elif isinstance(spec, list):
        spec = "choice:" + ",".join(_toml_value(v) for v in spec)
    elif not isinstance(spec, str):
        raise ValueError(f"--vary {key}: the spec must be a string like 1.6:1.9; got {spec!r}")
    parts = spec.split(":")
    head = parts[0].strip().lower()
    if head == "choice":
        body = spec.split(":", 1)[1] if ":" in spec else ""
        vals = [_parse_value(v.strip()) for v in body.split(",") if v.strip()]
        if not vals:
            raise ValueError(f"--vary {key}=choice: give at least one value, e.g. choice:A,B,C")
        if any(isinstance(v, (list, dict)) for v in vals):
            raise ValueError(f"--vary {key}: choice values must be numbers, booleans or strings")
        nums = [isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals]
        if any(nums) and not all(nums):
            raise ValueError(
                f"--vary {key}: choice values must all be numbers or all be words; got {body!r}"
            )
        if all(nums) and any(isinstance(v, float) for v in vals):
            vals = [float(v) for v in vals]
        return Distribution(key, path, index, "choice", tuple(vals))
    if head in _KINDS:
        kind, nums_txt = head, parts[1:]
    elif len(parts) == 2:
        kind, nums_txt = "uniform", parts
    else:
        raise ValueError(
            f"--vary {key}={spec}: unknown distribution; use LOW:HIGH, normal:MEAN:STD, "
            "loguniform:LOW:HIGH, choice:A,B,C or scale:LOW:HIGH"
        )
    if len(nums_txt) != 2:
        want = "MEAN:STD" if kind == "normal" else "LOW:HIGH"
        raise ValueError(f"--vary {key}={spec}: {kind} takes two numbers, {kind}:{want}")
    a = _number(nums_txt[0], key, "MEAN" if kind == "normal" else "LOW")
    b = _number(nums_txt[1], key, "STD" if kind == "normal" else "HIGH")
    if kind == "normal":
        if b < 0:
            raise ValueError(f"--vary {key}={spec}: the standard deviation must be >= 0")
    elif a > b:
        raise ValueError(f"--vary {key}={spec}: LOW must not exceed HIGH (swap them)")
    if kind == "loguniform" and a <= 0:
        raise ValueError(f"--vary {key}={spec}: loguniform needs 0 < LOW")
    return Distribution(key, path, index, kind, (a, b))


def _as_distributions(vary) -> list[Distribution]:
    if vary is None:
        return []
    if isinstance(vary, str):
        vary = [vary]
    if isinstance(vary, dict):
        out = [d if isinstance(d, Distribution) else parse_vary(k, d) for k, d in vary.items()]
    else:
        out = [v if isinstance(v, Distribution) else parse_vary(v) for v in vary]
    seen: dict[str, str] = {}
    for d in out:
        if d.key in seen:
            raise ValueError(f"--vary {d.key} is given twice; keep one")
        other = [k for k in seen if _path_of(k) == d.path and (k == d.path or d.key == d.path)]
        if other:
            raise ValueError(
                f"--vary {d.key} and --vary {other[0]} change the same field; vary either the "
                "whole field or its entries"
            )
        seen[d.key] = d.path
    return out


def _path_of(key: str) -> str:
    return key.split("[", 1)[0]


# ------------------------------------------------------------------ schema checks
def _leaf_type(ann) -> str:
    """'float', 'int', 'bool', 'str', 'vector' (list of numbers) or 'other'."""
    origin = typing.get_origin(ann)
    if origin is typing.Annotated:  # the schema's strict numbers (schema.Num, Int, Bool)
        return _leaf_type(typing.get_args(ann)[0])
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        return _leaf_type(args[0]) if len(args) == 1 else "other"
    if origin is typing.Literal:
        return "str"
    if origin is list:
        (arg,) = typing.get_args(ann) or (None,)
        return "vector" if _leaf_type(arg) in ("float", "int") else "other"
    if ann is bool:
        return "bool"
    if ann is int:
        return "int"
    if ann is float:
        return "float"
    if ann is str:
        return "str"
    return "other"


def _resolve(d: Distribution, base) -> Distribution:
    """Check ``d``'s field against the schema; fill in its type and the scenario's value."""
    from phuav.app.schema import Scenario, _submodel

    model, obj = Scenario, base
    keys = d.path.split(".")
    for depth, k in enumerate(keys):
        f = model.model_fields.get(k)
        if f is None:
            scope = ".".join(keys[:depth])
            names = [f"{scope}.{n}" if scope else n for n in model.model_fields]
            cands = difflib.get_close_matches(d.path, names, n=1, cutoff=0.5)
            if not cands:
                cands = [
                    f"{scope}.{c}" if scope else c
                    for c in difflib.get_close_matches(k, list(model.model_fields), n=1, cutoff=0.5)
                ]
            hint = f"; did you mean '{cands[0]}'?" if cands else ""
            where = f"in {scope}" if scope else "at the top level"
            raise ValueError(
                f"--vary {d.key}: unknown field '{k}' {where}{hint} "
                "(`phuav show NAME` prints a scenario's fields)"
            )
        obj = getattr(obj, k, None) if obj is not None else None
        sub = _submodel(f.annotation, in_lists=False)  # a list of tables is a value here
        if depth < len(keys) - 1:
            if sub is None:
                raise ValueError(
                    f"--vary {d.key}: '{'.'.join(keys[: depth + 1])}' is a value, not a table"
                )
            if obj is None:  # an optional table the scenario leaves out: its defaults
                try:
                    obj = sub()
                except ValueError:
                    obj = None
            model = sub
            continue
        if sub is not None:
            raise ValueError(
                f"--vary {d.key}: '{d.path}' is a table; vary one of its fields, e.g. "
                f"{d.path}.{next(iter(sub.model_fields))}"
            )
        leaf = _leaf_type(f.annotation)
        value = obj if obj is not None else (None if f.is_required() else f.get_default())
    return _check_leaf(d, leaf, value)


def _check_leaf(d: Distribution, leaf: str, value) -> Distribution:
    key, kind = d.key, d.kind
    if leaf == "other":
        raise ValueError(f"--vary {key}: this field cannot be sampled (only numbers and words)")
    if leaf == "vector":
        vec = [float(x) for x in (value or [])]
        if d.index is None:
            if kind != "scale":
                raise ValueError(
                    f"--vary {key}: {d.path} is a list of {len(vec)} numbers; scale all its "
                    f"entries with {d.path}=scale:LOW:HIGH or vary one with {d.path}[0]=LOW:HIGH"
                )
        elif not 0 <= d.index < len(vec):
            raise ValueError(
                f"--vary {key}: {d.path} has {len(vec)} entries here; the index must be "
                f"0..{len(vec) - 1}"
            )
        if kind == "choice" and not all(isinstance(v, (int, float)) for v in d.params):
            raise ValueError(f"--vary {key}: the choices must be numbers")
        return dataclasses.replace(d, vtype="float", base=vec)
    if d.index is not None:
        raise ValueError(f"--vary {key}: {d.path} is a single value; drop the [index]")
    if leaf in ("str", "bool"):
        if kind != "choice":
            raise ValueError(
                f"--vary {key}: {d.path} is a {'word' if leaf == 'str' else 'boolean'}; "
                "use choice:A,B (e.g. "
                + ("choice:true,false)" if leaf == "bool" else "choice:body,tip)")
            )
        return dataclasses.replace(d, vtype="other", base=value)
    if kind == "choice" and not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in d.params
    ):
        raise ValueError(f"--vary {key}: {d.path} is a number; the choices must be numbers")
    if leaf == "int":
        if kind in ("normal", "loguniform", "scale"):
            raise ValueError(
                f"--vary {key}: {d.path} is an integer; use LOW:HIGH (integers, both "
                "included) or choice:A,B,C"
            )
        if kind == "uniform" and not all(float(p).is_integer() for p in d.params):
            raise ValueError(f"--vary {key}: {d.path} is an integer; LOW and HIGH must be too")
        if kind == "choice" and not all(float(p).is_integer() for p in d.params):
            raise ValueError(f"--vary {key}: {d.path} is an integer; the choices must be too")
        return dataclasses.replace(d, vtype="int", base=value)
    if kind == "scale" and value is None:
        raise ValueError(
            f"--vary {key}: {d.path} is not set in this scenario, so there is nothing to scale; "
            "give LOW:HIGH instead"
        )
    return dataclasses.replace(d, vtype="float", base=value)
