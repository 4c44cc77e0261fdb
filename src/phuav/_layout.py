"""Declared layouts of the packed arrays that the compiled code reads.

The compiled path passes flat float64 arrays (a vehicle's parameters, the
energy accumulators, a log row ...) because numba handles them fastest.  The
meaning of every slot is declared once, as a :class:`Layout` of named fields
with a size and a unit; every offset is derived from that declaration::

    ACC = Layout("acc", [
        ("E_damp", 1, "J", "∫ Tᵀ K_d T dt, damping-injection dissipation (51)"),
        ...
    ])
    A = ACC.idx          # a namedtuple of offsets, a compile-time constant in numba
    acc[A.E_damp] += ...

``ACC.idx`` is a plain namedtuple of ints: numba freezes a global tuple into
the machine code, so ``acc[A.E_damp]`` costs what ``acc[0]`` did.  A field of
size > 1 starts at its offset (``veh[V.Jinv + 3 * i + j]``).  The same
declaration names the columns of logs and tables (:meth:`Layout.names`,
:meth:`Layout.units`), so a new slot is one line in one place.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass

__all__ = ["Field", "Layout"]


@dataclass(frozen=True)
class Field:
    """One named slot (or run of slots) of a packed array."""

    name: str
    size: int
    unit: str = ""
    doc: str = ""


class Layout:
    """A packed float64 array's fields, in order, with derived offsets.

    ``fields`` is a sequence of :class:`Field` or ``(name, size[, unit[, doc]])``
    tuples.  ``idx`` is the namedtuple of offsets, ``size`` the total length.
    """

    def __init__(self, name: str, fields):
        fs = tuple(f if isinstance(f, Field) else Field(*f) for f in fields)
        names = [f.name for f in fs]
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"layout {name!r} declares {dup} twice")
        offsets = []
        off = 0
        for f in fs:
            if not (isinstance(f.size, int) and f.size >= 1):
                raise ValueError(f"layout {name!r}: field {f.name!r} needs a size >= 1")
            offsets.append(off)
            off += f.size
        self.name = name
        self.fields = fs
        self.size = off
        self.idx = namedtuple(f"{name}_offsets", names)(*offsets)
        self._by_name = {f.name: (o, f) for o, f in zip(offsets, fs)}

    def field(self, name: str) -> Field:
        return self._by_name[name][1]

    def slice(self, name: str) -> slice:
        """The slots of field ``name``, as a slice of the packed array."""
        o, f = self._by_name[name]
        return slice(o, o + f.size)

    def names(self) -> list[str]:
        return [f.name for f in self.fields]

    def entry_names(self) -> list[str]:
        """One name per slot: a field's own name if it has one slot, else
        ``name_0`` .. ``name_{size-1}``."""
        out = []
        for f in self.fields:
            out += [f.name] if f.size == 1 else [f"{f.name}_{i}" for i in range(f.size)]
        return out

    def units(self) -> dict[str, str]:
        return {f.name: f.unit for f in self.fields}

    def docs(self) -> dict[str, str]:
        return {f.name: f.doc for f in self.fields}

    def __len__(self) -> int:
        return self.size

    def __repr__(self) -> str:
        parts = ", ".join(f"{f.name}[{f.size}]" if f.size > 1 else f.name for f in self.fields)
        return f"Layout({self.name!r}: {parts}; size {self.size})"
