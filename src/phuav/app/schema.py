"""Scenario files: a whole experiment as a validated TOML document.

A scenario names the vehicle, the controller and its gains, the environment,
sensing and timing, the set-points over time, the duration and the seed.  The
schema (pydantic) documents every field with its unit, fills defaults, and
rejects unknown keys with a suggestion.  Built-in scenarios ship as TOML files
in ``phuav/app/scenarios/``; ``phuav show NAME`` prints one for copying.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
import types
import typing
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    field_validator,
    model_validator,
)

from phuav.model.betax import BETAX
from phuav.model.checks import matrix, require_positive_definite
from phuav.model.constants import MAX_LATENCY

__all__ = [
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "builtin_names",
    "builtin_text",
    "build",
]

#: Numbers as the scenario takes them: a float (an integer is one too) but never
#: a boolean; integers and booleans strictly themselves.  Containers stay lax, so
#: the Python API may pass tuples where TOML has arrays.
Num = Annotated[float, Strict()]
Int = Annotated[int, Strict()]
Bool = Annotated[bool, Strict()]
Vec3 = Annotated[list[Num], Field(min_length=3, max_length=3)]


class ScenarioError(ValueError):
    """A scenario file or override is invalid; the message says how to fix it."""


#: Stated bounds of the scenario's quantities (beyond them a run means nothing
#: physical, or would not fit in memory); each is named in its error message.
MAX_DURATION = 1.0e6  # s, about 11.6 days of simulated flight
MAX_GAIN = 1.0e6  # |entry| of K_t (N/m), K_o (N m/rad), K_d


class _Model(BaseModel):
    # no NaN or Inf anywhere (_explain gives NaN its own message); strict scalars: Num
    model_config = ConfigDict(
        extra="forbid", frozen=False, validate_assignment=True, allow_inf_nan=False
    )


class VehicleCfg(_Model):
    """The vehicle (docs/model.md §2); defaults are the paper's betaX (:mod:`phuav.model.betax`)."""

    preset: Literal["betax"] = Field("betax", description="vehicle family")
    mass: Num = Field(BETAX["mass"], gt=0, le=1.0e4, description="kg")
    J: list[Num] = Field(list(BETAX["J"]), description="kg m^2: diagonal (3) or row-major 3x3 (9)")
    L: Num = Field(BETAX["L"], gt=0, le=100.0, description="m, arm length")
    alpha_deg: Num = Field(BETAX["alpha_deg"], gt=0, lt=90, description="deg, cant angle α*")
    drag_ratio: Num = Field(
        BETAX["drag_ratio"], ge=0, le=1.0, description="m, drag-to-thrust ratio γ"
    )
    k_f: Num = Field(BETAX["k_f"], gt=0, le=1.0, description="N/(rad/s)^2, thrust constant")
    omega_max: Num = Field(BETAX["omega_max"], gt=0, le=1.0e5, description="rad/s, top rotor speed")
    thrust_min: Num | None = Field(
        None, ge=0, description="N, idle thrust (default: phuav.model.betax.IDLE_THRUST)"
    )
    tau_m: Num = Field(BETAX["tau_m"], ge=0, le=10.0, description="s, motor time constant")
    ee_control_point: Num = Field(
        BETAX["ee_control_point"], description="m, end-effector tip along body +x"
    )
    com_offset: Vec3 = Field(
        [0.0, 0.0, 0.0],
        description="m, true CoM from the geometric centre; the "
        "allocation keeps assuming 0 (model error)",
    )
    allocation: Literal["clip", "priority", "priority-force"] = Field(
        "clip",
        description="'clip': M⁺W clipped rotor by rotor (the paper's); 'priority': torque "
        "first, box-constrained least squares; 'priority-force': force first "
        "(docs/model.md §2.4)",
    )

    @field_validator("J")
    @classmethod
    def _j(cls, v):
        if len(v) not in (3, 9):
            raise ValueError("J must have 3 (diagonal) or 9 (row-major 3x3) entries, in kg m^2")
        return v


class TankCfg(_Model):
    """The energy tank (docs/model.md §3.8).

    Defaults: ``initial`` 5 J holds the spring energy of the paper's deepest push
    (½ K_t d² = ½·12·0.85² ≈ 4.3 J) with a margin, so wall-push reaches its
    force limit on the tank alone; ``min`` 0.1 J is the reserve that keeps the
    tank's state away from zero (and the controller able to retreat); ``max``
    10 J (twice ``initial``) caps what damping can refill, so a long run cannot
    hoard energy and release it at once (a contact loss).

    The governor (docs/model.md §3.8): ``margin`` 0.2 N is 1.2 % of the rotors'
    thrust range and eight times what the estimate's position noise moves the
    demand at K_t = 50 N/m; ``max_yield_deg`` 15° covers the stronger wind of
    the README (at most 9°) while a push pitched by 20° with 30 ms of latency is
    lost; ``yield_rate_deg`` 10°/s is fast beside the attitude loop's ~4.5 s.
    """

    enabled: Bool = Field(
        False, description="route the controller's non-passive power through the tank"
    )
    initial: Num = Field(5.0, gt=0, description="J, tank energy at t = 0")
    min: Num = Field(0.1, gt=0, description="J, lowest tank energy (T_min > 0)")
    max: Num = Field(10.0, gt=0, description="J, highest tank energy (more is spilled)")
    governor: Bool = Field(
        True,
        description="keep the set-point's static demand within the thrust limits: "
        "yield its attitude, hold its advance (docs/model.md §3.8)",
    )
    margin: Num = Field(0.2, ge=0, description="N, thrust the governor keeps clear of each limit")
    max_yield_deg: Num = Field(15.0, ge=0, le=90, description="deg, the attitude's largest yield")
    yield_rate_deg: Num = Field(10.0, ge=0, description="deg/s, the yield's fastest change")


class ForceCfg(_Model):
    """The explicit force loop around the EB-PBC (docs/model.md §3.10).

    Default gain 0.02 m/(N s): with K_t = 12 N/m in series with the stiff wall
    the force follows its target with a time constant of about 1/(k_F K_t) ≈ 4 s,
    slow beside the impedance's own dynamics; the guard's 0.3 N beyond 0.3 m
    reads a lost surface where the sensor's 0.02 N noise never would.
    """

    enabled: Bool = Field(False, description="regulate the contact force (needs a wall)")
    target: list[Annotated[list[Num], Field(min_length=2, max_length=2)]] = Field(
        [[0.0, 5.0]], description="[[t (s), F (N)], ...]: the force target, piecewise linear"
    )
    gain: Num = Field(0.02, gt=0, description="m/(N s): depth rate per newton of error")
    depth_max: Num = Field(1.0, gt=0, description="m: the deepest set-point offset")
    lost_force: Num = Field(0.3, gt=0, description="N: below this, deep in, the surface is lost")
    lost_depth: Num = Field(0.3, gt=0, description="m: the depth beyond which that applies")


class ControllerCfg(_Model):
    """EB-PBC gains (Section VII: the paper's values are the defaults)."""

    type: Literal["ebpbc"] = Field("ebpbc", description="controller")
    K_t: list[Num] = Field([12.0, 12.0, 12.0], description="N/m: diagonal (3) or 3x3 (9)")
    K_o: list[Num] = Field([0.8, 0.8, 0.5], description="N m/rad: diagonal (3) or 3x3 (9)")
    K_d: list[Num] = Field(
        [3.6, 3.5, 2.1, 7.0, 7.0, 7.0],
        description="diagonal (6) or 6x6 (36): N m s/rad first, then N s/m",
    )
    mass: Num | None = Field(
        None, gt=0, description="kg, for gravity compensation (default: vehicle's)"
    )
    center_of_stiffness: Literal["body", "tip"] = Field(
        "body", description="'body' for motion control, 'tip' for interaction (Ψ_CS = Ψ_E)"
    )
    feedforward: Bool = Field(
        False,
        description="tracking feedforward from the reference's twist and rate "
        "(docs/model.md §3.9; model inertia: the vehicle's)",
    )
    tank: TankCfg = Field(default_factory=TankCfg)
    force: ForceCfg = Field(default_factory=ForceCfg)

    @model_validator(mode="after")
    def _no_tank_with_feedforward(self):
        if self.force.enabled and self.tank.enabled:
            raise ValueError(
                "controller.force with controller.tank.enabled is not built yet (the tank's "
                "law has no force loop); turn one of them off"
            )
        if self.feedforward and self.tank.enabled:
            raise ValueError(
                "controller.feedforward with controller.tank.enabled is not built yet "
                "(the tank's law is the regulation law); turn one of them off"
            )
        return self


class InitialCfg(_Model):
    position: Vec3 = Field([0.0, 0.0, 0.0], description="m, CoM in Ψ_I")
    rpy_deg: Vec3 = Field([0.0, 0.0, 0.0], description="deg, ZYX roll, pitch, yaw")
    twist: list[Num] = Field(
        [0.0] * 6, min_length=6, max_length=6, description="body twist (ω rad/s, v m/s)"
    )


class KeyframeCfg(_Model):
    t: Num = Field(ge=0, description="s")
    position: Vec3 = Field(description="m, desired position of Ψ_CS")
    rpy_deg: Vec3 = Field([0.0, 0.0, 0.0], description="deg, desired ZYX angles")
    velocity: Vec3 | None = Field(
        None, description="m/s, the position's rate here (min-jerk only; default: at rest)"
    )
    rpy_rate_deg: Vec3 | None = Field(
        None, description="deg/s, the angles' rates here (min-jerk only; default: at rest)"
    )
    acceleration: Vec3 | None = Field(
        None, description="m/s^2, the position's second rate here (min-jerk only; default: 0)"
    )
    K_t: list[Num] | None = Field(
        None,
        description="N/m, stiffness from this time on, diagonal (3) or 3x3 (9); "
        "linear between the keyframes that set it (variable stiffness, paid by the tank)",
    )
    K_o: list[Num] | None = Field(
        None, description="N m/rad, as K_t for the orientational stiffness"
    )


class ReferenceCfg(_Model):
    interpolation: Literal["linear", "step", "min-jerk"] = Field(
        "linear",
        description="between keyframes: 'linear' ramps, 'step' (held until the next) or "
        "'min-jerk' (smooth quintics through the keyframes, with their velocities)",
    )
    keyframes: list[KeyframeCfg] = Field(
        default_factory=lambda: [KeyframeCfg(t=0.0, position=[0.0, 0.0, 0.0])]
    )


class SensorCfg(_Model):
    noise_std: Num = Field(0.02, ge=0, description="N, white noise on each force axis")
    bias: Num = Field(0.0, description="N, offset on each force axis")
    torque_noise_std: Num = Field(0.0005, ge=0, description="N m, noise on each torque axis")
    torque_bias: Num = Field(0.0, description="N m, offset on each torque axis")
    cutoff_hz: Num = Field(0.0, ge=0, description="Hz, first-order low-pass; 0 = unfiltered")


class WallCfg(_Model):
    point: Vec3 = Field([1.0, 0.0, 0.0], description="m, a point of the wall plane")
    normal: Vec3 = Field([-1.0, 0.0, 0.0], description="unit normal, out of the wall")
    stiffness: Num = Field(1.0e4, gt=0, le=1.0e9, description="N/m")
    damping: Num = Field(
        1.0e5, ge=0, le=1.0e10, description="N s/m^2, Hunt-Crossley: F = k d + c d ḋ"
    )
    friction: Num = Field(0.3, ge=0, le=10.0, description="Coulomb coefficient")
    friction_eps: Num = Field(1.0e-2, gt=0, description="m/s, friction regularisation")
    sensor: SensorCfg = Field(default_factory=SensorCfg)
    until: Num | None = Field(
        None,
        gt=0,
        description="s, the wall is withdrawn at this time (a contact loss); default: never",
    )


class WindCfg(_Model):
    mean: Vec3 = Field([0.0, 0.0, 0.0], description="m/s, in Ψ_I")
    gust_std: Num = Field(0.0, ge=0, description="m/s per axis")
    correlation_time: Num = Field(2.0, gt=0, description="s")
    drag_linear: Num = Field(0.0, ge=0, description="N s/m")
    drag_quadratic: Num = Field(0.06, ge=0, description="N s^2/m^2")


class EnvironmentCfg(_Model):
    wall: WallCfg | None = None
    wind: WindCfg | None = None


class ObserverCfg(_Model):
    """The external-wrench observer (docs/model.md §5).

    Default gain 5 1/s: a time constant of ~0.2 s, and with the experiments'
    1 cm/s velocity noise ~0.09 N of force noise (K_O m σ_v): fast enough to
    follow the wall-push ramp, quiet enough for a force loop.
    """

    enabled: Bool = Field(False, description="run the momentum observer, log W_est_*")
    gain: Num | Annotated[list[Num], Field(min_length=6, max_length=6)] = Field(
        5.0, description="1/s, K_O: one number, or six (τ_x, τ_y, τ_z, f_x, f_y, f_z)"
    )
    as_sensed: Bool = Field(
        False, description="the controller's sensed wrench is the estimate (no F/T sensor)"
    )


class SensingCfg(_Model):
    position_noise: Num = Field(0.0, ge=0, description="m")
    attitude_noise: Num = Field(0.0, ge=0, description="rad")
    gyro_noise: Num = Field(0.0, ge=0, description="rad/s")
    velocity_noise: Num = Field(0.0, ge=0, description="m/s")
    latency: Num = Field(0.0, ge=0, le=MAX_LATENCY, description="s")
    observer: ObserverCfg = Field(default_factory=ObserverCfg)


class TimingCfg(_Model):
    physics_dt: Num = Field(1.0e-3, gt=0, le=0.1, description="s")
    control_rate: Num = Field(100.0, gt=0, le=1.0e4, description="Hz")


class CompareCfg(_Model):
    """One row of the paper-versus-simulation table (:mod:`phuav.app.paper`)."""

    quantity: str = Field(description="what is compared, in words")
    paper: str = Field(description="the paper's value, as the paper states it")
    metric: str = Field(description="the run's value: a metric of phuav.app.paper.METRICS")
    after: Num | None = Field(None, ge=0, description="s, only the log from this time on")
    until: Num | None = Field(None, ge=0, description="s, and up to this time (slide)")
    rotor: Int | None = Field(None, ge=1, description="rotor number, for 'rotor_off'")

    @model_validator(mode="after")
    def _known(self):
        from phuav.app.paper import METRICS

        if self.metric not in METRICS:
            raise ValueError(
                f"paper.compare: metric {self.metric!r} is not one of {sorted(METRICS)}"
            )
        if self.metric == "rotor_off" and self.rotor is None:
            raise ValueError("paper.compare: metric 'rotor_off' needs rotor = N (1-based)")
        return self


class PaperCfg(_Model):
    """What the paper reports for this experiment, for the run's printout."""

    notes: str = Field("", description="what the paper reports, printed after the run")
    compare: list[CompareCfg] = Field(
        default_factory=list, description="rows of the paper-versus-simulation table"
    )


class Scenario(_Model):
    """A complete, validated experiment."""

    name: str = Field("custom", description="scenario name (output folder out/NAME)")
    description: str = Field("", description="one line shown by `phuav list`")
    duration: Num = Field(20.0, gt=0, le=MAX_DURATION, description="s")
    seed: Int = Field(0, ge=0, description="seeds every random stream (gusts, sensor noise)")
    ideal: Bool = Field(False, description="continuous control law, no motor lag, no limits")
    vehicle: VehicleCfg = Field(default_factory=VehicleCfg)
    controller: ControllerCfg = Field(default_factory=ControllerCfg)
    initial: InitialCfg = Field(default_factory=InitialCfg)
    reference: ReferenceCfg = Field(default_factory=ReferenceCfg)
    environment: EnvironmentCfg = Field(default_factory=EnvironmentCfg)
    sensing: SensingCfg = Field(default_factory=SensingCfg)
    timing: TimingCfg = Field(default_factory=TimingCfg)
    paper: PaperCfg = Field(default_factory=PaperCfg)


# ------------------------------------------------------------------ loading
def _fields_of(model: type[BaseModel], path: tuple) -> list[str]:
    m = model
    for key in path:
        f = m.model_fields.get(str(key))
        if f is None:
            return []
        ann = f.annotation
        sub = _submodel(ann)
        if sub is None:
            return []
        m = sub
    return list(m.model_fields)


def _submodel(ann, *, in_lists: bool = True):
    """The table (a pydantic model) a field's annotation holds, or None for a value.

    ``X``, ``X | None`` give ``X``; so does ``list[X]`` (a list of tables, such
    as ``reference.keyframes``) unless ``in_lists`` is false, as for the sweep,
    which can only vary a value.
    """
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    if not in_lists and typing.get_origin(ann) not in (typing.Union, types.UnionType):
        return None
    for a in getattr(ann, "__args__", ()) or ():
        if isinstance(a, type) and issubclass(a, BaseModel):
            return a
    return None


#: The first word of a field's description when it is a unit (``"kg"``,
#: ``"N/m: diagonal ..."``, ``"m, arm length"``): :func:`field_unit`.
_UNIT_WORDS = {"kg", "m", "s", "Hz", "N", "J", "deg", "rad", "rad/s", "m/s", "N/m", "N/(rad/s)^2"}


def field_unit(dotted: str) -> str:
    """The unit of a scenario field (``"vehicle.mass"`` → ``"kg"``), or ``""``.

    Read from the field's description, whose first words are its unit by this
    module's convention; ``""`` for a field without a unit or not found."""
    m: type[BaseModel] | None = Scenario
    f = None
    for key in dotted.split("."):
        f = m.model_fields.get(key) if m is not None else None
        if f is None:
            return ""
        m = _submodel(f.annotation)
    words = (f.description or "").split(",")[0].split(":")[0].split()
    if not words or words[0] not in _UNIT_WORDS:
        return ""
    unit = [words[0]]
    for w in words[1:]:  # "kg m^2", "N m/rad"; not "m/s per axis"
        if not re.fullmatch(r"[A-Za-z]*[/^][A-Za-z0-9/^()]*", w):
            break
        unit.append(w)
    return " ".join(unit)


def _explain(err: ValidationError, source: str) -> ScenarioError:
    lines = []
    for e in err.errors():
        loc = tuple(x for x in e["loc"] if not isinstance(x, int) or True)
        where = ".".join(str(x) for x in loc)
        if e["type"] == "extra_forbidden":
            key = str(loc[-1])
            parent = tuple(x for x in loc[:-1] if not isinstance(x, int))
            cands = difflib.get_close_matches(key, _fields_of(Scenario, parent), n=1, cutoff=0.5)
            hint = f"; did you mean '{cands[0]}'?" if cands else ""
            scope = ".".join(map(str, parent)) or "the top level"
            lines.append(f"unknown key '{key}' in {scope}{hint}")
        elif e["type"] == "finite_number":
            x = e.get("input")
            what = "NaN (not a number)" if isinstance(x, float) and math.isnan(x) else repr(x)
            lines.append(f"{where} is {what}: give a finite number")
        elif e["type"] in ("float_type", "int_type") and isinstance(e.get("input"), bool):
            lines.append(f"{where}: {e.get('input')!r} is a boolean, not a number: give a number")
        else:
            lines.append(f"{where}: {e['msg']} (got {e.get('input')!r})")
    return ScenarioError(f"{source}: " + "; ".join(lines))


def builtin_names() -> list[str]:
    """Names of the scenarios that ship with phuav."""
    d = resources.files("phuav.app") / "scenarios"
    return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    """The TOML text of a built-in scenario."""
    p = resources.files("phuav.app") / "scenarios" / f"{name}.toml"
    if not p.is_file():
        cands = difflib.get_close_matches(name, builtin_names(), n=1)
        hint = f"; did you mean '{cands[0]}'?" if cands else ""
        raise ScenarioError(
            f"no built-in scenario '{name}'{hint} "
            "(phuav list shows them; or give a path to a .toml file)"
        )
    return p.read_text()


def scenario_source(name_or_path: str | Path) -> tuple[str, Path | None]:
    """The TOML text of a scenario file (by path) or a built-in (by name), and the path.

    Raises :class:`ScenarioError` for a missing file or an unknown name (with a
    suggestion).
    """
    src = str(name_or_path)
    p = Path(src)
    # a folder named like a built-in (out/wall-push, or a run's folder in the
    # working directory) must not hide the built-in
    if p.is_dir() and src in builtin_names():
        return builtin_text(src), None
    if src.endswith(".toml") or p.exists():
        if p.is_dir():
            raise ScenarioError(f"{src} is a folder, not a scenario file (a .toml file)")
        if not p.is_file():
            raise ScenarioError(f"scenario file not found: {src}")
        try:
            return p.read_bytes().decode("utf-8"), p
        except UnicodeDecodeError as e:
            raise ScenarioError(
                f"{src}: not a text file (byte {e.start} is not UTF-8); a scenario is a "
                "TOML text file (phuav show NAME prints one to start from)"
            ) from None
    return builtin_text(src), None


def _parse_value(text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _set(d: dict, dotted: str, value):
    keys = dotted.split(".")
    cur = d
    for k in keys[:-1]:
        nxt = cur.get(k)
        if nxt is None:
            nxt = {}
            cur[k] = nxt
        if not isinstance(nxt, dict):
            raise ScenarioError(f"override {dotted}: '{k}' is not a table")
        cur = nxt
    cur[keys[-1]] = value


def load_scenario(name_or_path: str | Path, overrides=None, **kw) -> Scenario:
    """Load a built-in scenario by name or a TOML file by path, with overrides.

    ``overrides`` is a mapping or a list of ``"a.b=value"`` strings (values in
    TOML syntax, e.g. ``controller.K_t=[20,20,20]``); keyword arguments use
    ``__`` for dots (``controller__K_t=[20, 20, 20]``).
    """
    src = str(name_or_path)
    text, _ = scenario_source(src)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{src}: not valid TOML: {e}") from None
    except RecursionError:
        raise ScenarioError(
            f"{src}: nested too deeply to be a scenario (arrays or tables inside each "
            "other thousands of levels deep); check the file"
        ) from None
    items = []
    if isinstance(overrides, dict):
        items += list(overrides.items())
    elif overrides:
        for o in overrides:
            if "=" not in o:
                raise ScenarioError(f"override '{o}' must look like field.path=value")
            k, v = o.split("=", 1)
            items.append((k.strip(), _parse_value(v.strip())))
    items += [(k.replace("__", "."), v) for k, v in kw.items()]
    for k, v in items:
        _set(data, k, v)
    try:
        sc = Scenario.model_validate(data)
    except ValidationError as e:
        raise _explain(e, src) from None
    _check_gains(sc, src)
    _check_consistency(sc, src)
    return sc


def _matrix(vals, n, name, unit, *, symmetric=False):
    """A scenario's matrix: n numbers (the diagonal) or n² (row-major), see :func:`matrix`."""
    try:
        return matrix(name, vals, n, unit, row_major=True, symmetric=symmetric)
    except ValueError as e:
        raise ScenarioError(str(e)) from None


_GAIN_UNITS = {"K_t": "N/m", "K_o": "N m/rad", "K_d": "N m s/rad, then N s/m"}


def _check_gains(sc: Scenario, src: str):
    c = sc.controller
    gains = [
        (f"controller.{name}", vals, n, _GAIN_UNITS[name])
        for name, vals, n in (("K_t", c.K_t, 3), ("K_o", c.K_o, 3), ("K_d", c.K_d, 6))
    ]
    for i, k in enumerate(sc.reference.keyframes):
        for name in ("K_t", "K_o"):
            if getattr(k, name) is not None:
                gains.append((f"reference.keyframes[{i}].{name}", getattr(k, name), 3,
                              _GAIN_UNITS[name]))  # fmt: skip
    try:
        for label, vals, n, unit in gains:
            big = max((abs(v) for v in vals), default=0.0)
            if big > MAX_GAIN:
                raise ValueError(
                    f"{label} has an entry of {big:g} {unit}, beyond the stated bound "
                    f"{MAX_GAIN:g}: no rotor can follow such a gain; use a realistic value"
                )
            M = _matrix(vals, n, label, unit, symmetric=True)
            require_positive_definite(label, M)
    except ValueError as e:
        raise ScenarioError(f"{src}: {e}") from None
    t = c.tank
    if not t.min <= t.initial <= t.max:
        raise ScenarioError(
            f"{src}: controller.tank needs min <= initial <= max; got min={t.min}, "
            f"initial={t.initial}, max={t.max} (J)"
        )


def _check_consistency(sc: Scenario, src: str):
    """What no single field can check: keyframe order, latency against the run,
    the CoM inside the vehicle, the physics step against the controller's."""
    ts = [k.t for k in sc.reference.keyframes]
    for i in range(1, len(ts)):
        if not ts[i] > ts[i - 1]:
            raise ScenarioError(
                f"{src}: reference.keyframes[{i}].t = {ts[i]:g} s is not after "
                f"keyframes[{i - 1}].t = {ts[i - 1]:g} s: keyframe times must strictly "
                "increase; order them, one time each"
            )
    period = 1.0 / sc.timing.control_rate
    if sc.duration < period * (1 - 1e-9):
        raise ScenarioError(
            f"{src}: duration = {sc.duration:g} s is shorter than one controller tick "
            f"({period:g} s): lengthen it"
        )
    if sc.sensing.latency >= sc.duration:
        raise ScenarioError(
            f"{src}: sensing.latency = {sc.sensing.latency:g} s is not shorter than the run "
            f"(duration = {sc.duration:g} s): the controller would never see the vehicle; "
            "lower sensing.latency"
        )
    off = math.hypot(*sc.vehicle.com_offset)
    if off >= sc.vehicle.L:
        raise ScenarioError(
            f"{src}: vehicle.com_offset puts the centre of mass {off:g} m from the geometric "
            f"centre, outside the arms (L = {sc.vehicle.L:g} m); it must be shorter than L"
        )
    if sc.timing.physics_dt > period * (1 + 1e-9):
        raise ScenarioError(
            f"{src}: timing.physics_dt = {sc.timing.physics_dt:g} s is longer than the "
            f"controller's period (1/control_rate = {period:g} s); lower physics_dt"
        )


# ------------------------------------------------------------------ building
def _stiffness_keyframes(sc: Scenario, ctrl):
    """The (t, K_t, K_o) table of a scenario whose keyframes set a stiffness, or
    None: the controller's gains at t = 0, then each keyframe that sets K_t or
    K_o (the other one carried over from the previous entry)."""
    keys = [k for k in sc.reference.keyframes if k.K_t is not None or k.K_o is not None]
    if not keys:
        return None
    rows = [(0.0, ctrl.K_t, ctrl.K_o)]
    for k in sorted(keys, key=lambda k: k.t):
        Kt = rows[-1][1] if k.K_t is None else _matrix(k.K_t, 3, "K_t", _GAIN_UNITS["K_t"])
        Ko = rows[-1][2] if k.K_o is None else _matrix(k.K_o, 3, "K_o", _GAIN_UNITS["K_o"])
        if k.t == rows[-1][0]:
            rows[-1] = (k.t, Kt, Ko)
        else:
            rows.append((k.t, Kt, Ko))
    return rows


def build_vehicle(sc: Scenario, com_offset=None):
    """The scenario's vehicle (a betaX :class:`~phuav.model.vehicle.Hexarotor`);
    ``com_offset`` overrides the scenario's (the flight stack's nominal model)."""
    from phuav.model.vehicle import Hexarotor

    v = sc.vehicle
    return Hexarotor.betax(
        mass=v.mass,
        J=_matrix(v.J, 3, "vehicle.J", "kg m^2"),
        L=v.L,
        alpha_deg=v.alpha_deg,
        drag_ratio=v.drag_ratio,
        k_f=v.k_f,
        omega_max=v.omega_max,
        thrust_min=v.thrust_min,
        tau_m=v.tau_m,
        ee_control_point=v.ee_control_point,
        com_offset=v.com_offset if com_offset is None else com_offset,
    )


def _advance(sc) -> float:
    """The feedforward's shift of the held reference (docs/model.md §3.9): the
    hold's half tick, less the estimate's latency in whole ticks (none in the
    ideal loop, which measures the true state)."""
    rate = sc.timing.control_rate
    late = 0 if sc.ideal else round(sc.sensing.latency * rate)
    return (0.5 - late) / rate


def _sensing(s: SensingCfg):
    """model.sensing.Sensing from its table, with its observer when enabled."""
    from phuav.model.sensing import Sensing, WrenchObserver

    o = s.observer
    obs = WrenchObserver(gain=o.gain, as_sensed=o.as_sensed) if o.enabled else None
    return Sensing(**s.model_dump(exclude={"observer"}), observer=obs)


def build(sc: Scenario):
    """Turn a scenario into (Simulator, H0, T0) ready to run."""
    from phuav.control.ebpbc import EBPBC
    from phuav.lie import se3
    from phuav.model.environment import Environment, ForceSensor, Wall, Wind
    from phuav.model.reference import Schedule
    from phuav.model.sensing import Timing
    from phuav.sim.simulator import Simulator

    v = sc.vehicle
    veh = build_vehicle(sc)
    # the flight stack's allocation keeps assuming the CoM at the geometric centre
    nominal = build_vehicle(sc, (0.0, 0.0, 0.0)) if any(v.com_offset) else None
    c = sc.controller
    H_B_CS = veh.H_B_CS_tip if c.center_of_stiffness == "tip" else np.eye(4)
    ctrl = EBPBC(
        K_t=_matrix(c.K_t, 3, "K_t", _GAIN_UNITS["K_t"]),
        K_o=_matrix(c.K_o, 3, "K_o", _GAIN_UNITS["K_o"]),
        K_d=_matrix(c.K_d, 6, "K_d", _GAIN_UNITS["K_d"]),
        mass=c.mass if c.mass is not None else veh.mass,
        H_B_CS=H_B_CS,
        inertia=veh.J if c.feedforward else None,
        advance=_advance(sc) if c.feedforward else 0.0,
    )
    ref = Schedule([k.model_dump(exclude={"K_t", "K_o"}) for k in sc.reference.keyframes],
                   sc.reference.interpolation)  # fmt: skip
    stiffness = _stiffness_keyframes(sc, ctrl)
    if c.feedforward and stiffness is not None:
        raise ScenarioError(
            "controller.feedforward with keyframes that set K_t or K_o is not built yet (the "
            "variable stiffness runs through the tank's regulation law); drop one of them"
        )
    if c.tank.enabled or stiffness is not None:
        from phuav.control.tank import MAX_DELAY_TICKS, Governor, Observer, TankEBPBC

        ticks = int(round(sc.sensing.latency * sc.timing.control_rate))
        if ticks > MAX_DELAY_TICKS and c.tank.enabled:
            raise ScenarioError(
                f"controller.tank: sensing.latency = {sc.sensing.latency} s is {ticks} controller "
                f"ticks; the tank's passivity observer pairs at most {MAX_DELAY_TICKS}: lower "
                "sensing.latency or timing.control_rate, or set controller.tank.enabled = false"
            )

        try:
            ctrl = TankEBPBC(
                ebpbc=ctrl, initial=c.tank.initial, min=c.tank.min, max=c.tank.max,
                stiffness=stiffness, enforce=c.tank.enabled, H_ID0=ref(0.0),
                # a watching tank's observer is only reported: its delay may be clipped
                observer=Observer(min(ticks, MAX_DELAY_TICKS), 0.0 if sc.ideal else v.tau_m),
                governor=Governor(nominal or veh, c.tank.margin, c.tank.max_yield_deg,
                                  c.tank.yield_rate_deg) if c.tank.governor else None,
            )  # fmt: skip
        except ValueError as err:  # "tank governor margin must ..." -> controller.tank.margin
            if not str(err).startswith("tank governor "):
                raise
            raise ScenarioError(str(err).replace("tank governor ", "controller.tank.")) from None
    if c.force.enabled:
        from phuav.control.force import ForceEBPBC

        if sc.environment.wall is None or stiffness is not None:
            raise ScenarioError(
                "controller.force regulates the force on a wall: the scenario needs an "
                "[environment.wall] (and no K_t/K_o keyframes, which run through the tank)"
            )
        f = c.force
        try:
            ctrl = ForceEBPBC(
                ebpbc=ctrl, normal=sc.environment.wall.normal, target=f.target,
                period=1.0 / sc.timing.control_rate, gain=f.gain, depth_max=f.depth_max,
                lost_force=f.lost_force, lost_depth=f.lost_depth,
            )  # fmt: skip
        except ValueError as err:  # "force loop: target must ..." -> controller.force.target
            raise ScenarioError(str(err).replace("force loop: ", "controller.force.")) from None
    e = sc.environment
    wall = None
    if e.wall is not None:
        w = e.wall
        wall = Wall(
            point=tuple(w.point),
            normal=tuple(w.normal),
            stiffness=w.stiffness,
            damping=w.damping,
            friction=w.friction,
            friction_eps=w.friction_eps,
            sensor=ForceSensor(**w.sensor.model_dump()),
            until=math.inf if w.until is None else w.until,
        )
    wind = Wind(**{**e.wind.model_dump(), "mean": tuple(e.wind.mean)}) if e.wind else None
    env = Environment(wall=wall, wind=wind)
    sim = Simulator(
        veh,
        ctrl,
        reference=ref,
        environment=env,
        timing=Timing(**sc.timing.model_dump()),
        sensing=_sensing(sc.sensing),
        ideal=sc.ideal,
        seed=sc.seed,
        allocation_model=nominal,
        allocation=v.allocation,
    )
    H0 = se3.make_pose(se3.rpy_to_R(*np.radians(sc.initial.rpy_deg)), np.array(sc.initial.position))
    T0 = np.array(sc.initial.twist)
    return sim, H0, T0
