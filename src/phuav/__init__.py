"""phuav: port-Hamiltonian passivity-based control on SE(3) of fully-actuated UAVs.

Implements Rashad, Califano, Stramigioli, "Port-Hamiltonian Passivity-Based
Control on SE(3) of a Fully Actuated UAV for Aerial Physical Interaction
Near-Hovering", IEEE RA-L 4(4):4378–4385, 2019 [R19].  Equation numbers (n)
in docstrings are the paper's.

Quick start::

    import phuav
    sc = phuav.scenario("wall-push", duration=60.0)
    res = phuav.simulate(sc)
    res.to_pandas(); res.plot(); res.save("out/wall-push")
"""

from __future__ import annotations

__version__ = "0.1.0"

TYPE_CHECKING = False  # typing.TYPE_CHECKING, without importing typing

# The names below are imported on first access (PEP 562), so that ``import
# phuav`` and the command line load numba, pydantic and friends only when a
# command needs them.
_LAZY = {
    "se3": ".se3",
    "scenario": ".api",
    "simulate": ".api",
    "EBPBC": ".controller",
    "AssumptionWarning": ".controller",
    "costiffness": ".controller",
    "principal_axes": ".controller",
    "stiffness": ".controller",
    "Environment": ".environment",
    "ForceSensor": ".environment",
    "Wall": ".environment",
    "Wind": ".environment",
    "Keyframe": ".reference",
    "Schedule": ".reference",
    "Result": ".results",
    "Status": ".results",
    "Scenario": ".schema",
    "ScenarioError": ".schema",
    "Sensing": ".sensing",
    "Timing": ".sensing",
    "Simulator": ".simulator",
    "Hexarotor": ".vehicle",
    "LinearSpeedPWM": ".vehicle",
    "Multirotor": ".vehicle",
    "Rotor": ".vehicle",
}

if TYPE_CHECKING:  # pragma: no cover
    from . import se3
    from .api import scenario, simulate
    from .controller import EBPBC, AssumptionWarning, costiffness, principal_axes, stiffness
    from .environment import Environment, ForceSensor, Wall, Wind
    from .reference import Keyframe, Schedule
    from .results import Result, Status
    from .schema import Scenario, ScenarioError
    from .sensing import Sensing, Timing
    from .simulator import Simulator
    from .vehicle import Hexarotor, LinearSpeedPWM, Multirotor, Rotor


#: Submodules reachable as attributes (``phuav.vehicle``), imported on first access.
_SUBMODULES = {
    "analysis", "animation", "api", "baseline", "cli", "controller", "dynamics",
    "environment", "limits", "plotting", "reference", "report", "results", "schema",
    "se3", "sensing", "simulator", "sweep", "vehicle",
}  # fmt: skip


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None and name not in _SUBMODULES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    if mod is None or name == "se3":
        value = importlib.import_module(f".{name}", __name__)
        globals()[name] = value
        return value
    m = importlib.import_module(mod, __name__)
    value = getattr(m, name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY) | _SUBMODULES)


__all__ = [
    "__version__",
    "se3",
    "scenario",
    "simulate",
    "EBPBC",
    "AssumptionWarning",
    "costiffness",
    "stiffness",
    "principal_axes",
    "Environment",
    "ForceSensor",
    "Wall",
    "Wind",
    "Keyframe",
    "Schedule",
    "Result",
    "Status",
    "Scenario",
    "ScenarioError",
    "Sensing",
    "Timing",
    "Simulator",
    "Hexarotor",
    "LinearSpeedPWM",
    "Multirotor",
    "Rotor",
]
