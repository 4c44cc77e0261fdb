"""The Python API that mirrors the command line: ``scenario`` and ``simulate``."""

from __future__ import annotations

import warnings
from pathlib import Path

__all__ = ["scenario", "simulate"]


def scenario(name_or_path: str | Path, overrides=None, **fields):
    """The validated scenario of a built-in name or a TOML file, with overrides.

    ``overrides``: a mapping ``{"controller.K_t": [20, 20, 20]}`` or a list of
    ``"controller.K_t=[20,20,20]"`` strings (as ``phuav run --set``); keyword
    arguments name top-level fields (``duration=60``) or use ``__`` for dots
    (``controller__K_t=[20, 20, 20]``).
    """
    from phuav.app.schema import load_scenario

    return load_scenario(name_or_path, overrides, **fields)


def simulate(sc, *, progress=None, quiet_warnings: bool = False):
    """Run a scenario (a :class:`~phuav.scenario.Scenario`, a name or a path).

    Returns the :class:`~phuav.sim.results.Result`, which remembers the scenario
    (``result.meta["scenario"]``) so that ``result.save(dir)`` records it.
    """
    from phuav.app.schema import Scenario, build, load_scenario

    if not isinstance(sc, Scenario):
        sc = load_scenario(sc)
    with warnings.catch_warnings():
        if quiet_warnings:
            warnings.simplefilter("ignore")
        sim, H0, T0 = build(sc)
    res = sim.run(sc.duration, H0=H0, T0=T0, progress=progress)
    res.meta["scenario"] = sc.model_dump(mode="json")
    res.meta["scenario_name"] = sc.name
    from phuav.app.paper import record

    record(res, sc)
    return res
