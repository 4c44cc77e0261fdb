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
    "se3": ".lie.se3",
    "px4": ".bridges.px4",
    "scenario": ".app.api",
    "simulate": ".app.api",
    "EBPBC": ".control.ebpbc",
    "AssumptionWarning": ".control.ebpbc",
    "costiffness": ".control.ebpbc",
    "principal_axes": ".control.ebpbc",
    "stiffness": ".control.ebpbc",
    "Environment": ".model.environment",
    "ForceSensor": ".model.environment",
    "Wall": ".model.environment",
    "Wind": ".model.environment",
    "Keyframe": ".model.reference",
    "Schedule": ".model.reference",
    "Result": ".sim.results",
    "Status": ".sim.results",
    "Scenario": ".app.schema",
    "ScenarioError": ".app.schema",
    "Sensing": ".model.sensing",
    "Timing": ".model.sensing",
    "Simulator": ".sim.simulator",
    "Hexarotor": ".model.vehicle",
    "LinearSpeedPWM": ".model.vehicle",
    "Multirotor": ".model.vehicle",
    "Rotor": ".model.vehicle",
}

if TYPE_CHECKING:  # pragma: no cover
    from phuav.app.api import scenario, simulate
    from phuav.app.schema import Scenario, ScenarioError
    from phuav.bridges import px4
    from phuav.control.ebpbc import EBPBC, AssumptionWarning, costiffness, principal_axes, stiffness
    from phuav.lie import se3
    from phuav.model.environment import Environment, ForceSensor, Wall, Wind
    from phuav.model.reference import Keyframe, Schedule
    from phuav.model.sensing import Sensing, Timing
    from phuav.model.vehicle import Hexarotor, LinearSpeedPWM, Multirotor, Rotor
    from phuav.sim.results import Result, Status
    from phuav.sim.simulator import Simulator


#: Subpackages reachable as attributes (``phuav.model``), imported on first access;
#: ``phuav.se3`` is :mod:`phuav.lie.se3`, ``phuav.px4`` :mod:`phuav.bridges.px4`.
_SUBMODULES = {"lie", "model", "control", "sim", "bridges", "app"}
#: Modules reachable under a short name: ``phuav.se3``, ``phuav.px4``.
_MODULE_ALIASES = {"se3", "px4"}


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None and name not in _SUBMODULES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    if mod is None or name in _MODULE_ALIASES:
        value = importlib.import_module(mod or f".{name}", __name__)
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
    "px4",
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
