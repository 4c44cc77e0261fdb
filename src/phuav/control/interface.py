"""The one controller interface of phuav, compiled or in Python.

Every controller, the built-in EB-PBC and SplitPD included, is four
functions of the same inputs, compiled with numba to fixed signatures so that
the simulator's loop calls them through a function pointer (one compiled
loop serves every controller, at the same speed)::

    wrench(inp, p, x, W)            # the desired body wrench (τ, f) into W (6,)
    update(inp, p, x, W, x_next)    # the controller's next state into x_next
    potential(inp, p, x) -> float   # its stored energy V_c (J), gravity term apart
    dissipation(inp, p, x) -> float # the power its damping dissipates (W)

The log's ``ctrl_<name>`` columns at tick k hold the state after that
tick's update: the state in force until the next tick.

``inp`` is one :data:`CONTROLLER_INPUT` record: the time ``inp.t`` (s); the
estimated pose ``inp.H`` (4, 4) and body twist ``inp.T`` (ω, v); the
reference pose ``inp.H_ref``, its body twist ``inp.T_ref`` and the twist's
rate ``inp.dT_ref`` (zero while a keyframe holds); the sensed wrench
``inp.W_s`` (τ, f) that the environment applies to the vehicle, in Ψ_B at the
centre of mass, and ``inp.has_ws`` (False, and W_s zeros, without a force
sensor); ``inp.dW_c`` the allocation's ΔW_c = M λ − W of the previous tick
(Remark 3: what the rotors could not deliver of the last wrench; zeros at
t = 0 and in the ideal loop).  ``p`` (P,) are the controller's parameters, packed once; ``x``
(n_x,) its state, updated at the controller rate and logged as columns.

The simulator calls ``wrench`` and then ``update`` at every controller tick
on the estimate.  ``wrench`` is also the controller's *continuous* law: the
kernel evaluates it at every integrator stage on the true state (with x held)
for the ideal loop and for the energy account, where ``∫ Tᵀ (W_act − W) dt``
is ``E_mismatch``.  ``potential`` and ``dissipation`` describe the law's
energy: when ``Tᵀ W = −d/dt (V_c − m̂ g z) − D`` holds for the law (V_c the
potential, D the dissipation, m̂ :attr:`ControllerSpec.gravity_mass`), the
closed-loop balance ``H_cl + E_damp − E_mismatch − … = const`` with
``H_cl = ½ Pᵀ I⁻¹ P + V_c + (m − m̂) g z`` checks it on every run (see
docs/model.md).  A controller that does not provide them runs all the same;
its closed-loop balance is then not computed (NaN), the physical one is.

How the loop calls them: through first-class function pointers (one compiled
loop serves every controller), or, for a function set compiled with
``inline=KEY`` (phuav's own EB-PBC), directly: the set is passed to the loop as
an :class:`Inline` object whose numba type carries KEY, so numba compiles (and
caches) a copy of the loop with those functions inlined (at numba's IR level)
into the integrator's stages, as the law was before the interface existed.
The helpers :func:`wrench_of`, :func:`stage_wrench_of`, :func:`update_of`,
:func:`potential_of` and :func:`dissipation_of` are the loop's one way to call a
controller, for both; only the two at the stages inline an inlined set's law.
An inlined set costs a compile of its own loop on first use (and is cached, in
the folder keyed by phuav's source: an edit of phuav starts afresh); it is for
functions that are part of phuav's source, whose edits that key sees, not for a
user's controller, whose edit it would not see.

Write a controller's functions as plain Python with the signatures above and
compile them with :func:`compile_controller`; see ``examples/compiled_controller.py`` and the
README section "Writing a controller".  A Python object with
``control(inp, x) -> (W, x_next)`` (batched) or the older
``wrench(H_IB, T_B, H_ID) -> (N, 6)`` runs too, called from Python at every
tick (:class:`PythonController`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
from numba import from_dtype, njit, types
from numba.core.errors import NumbaExperimentalFeatureWarning
from numba.extending import NativeValue, models, overload, register_model, typeof_impl, unbox

from phuav._jit import JIT, compiling, inline_core, local

__all__ = [
    "CONTROLLER_INPUT",
    "ControllerFunctions",
    "ControllerSpec",
    "Inline",
    "PythonController",
    "compile_controller",
    "controller_spec",
]

# numba calls first-class function types experimental; phuav relies on them
# only for compiled functions with fixed signatures, which numba caches.
warnings.filterwarnings("ignore", category=NumbaExperimentalFeatureWarning)

#: One controller input record (see the module docstring), a numpy structured dtype.
CONTROLLER_INPUT = np.dtype(
    [
        ("t", "f8"),  # s
        ("H", "f8", (4, 4)),  # estimated pose H^I_B
        ("T", "f8", (6,)),  # estimated body twist (ω rad/s, v m/s)
        ("H_ref", "f8", (4, 4)),  # reference pose H^I_D
        ("T_ref", "f8", (6,)),  # its body twist (ω, v)
        ("dT_ref", "f8", (6,)),  # the twist's rate (rad/s², m/s²)
        ("W_s", "f8", (6,)),  # sensed wrench on the vehicle, Ψ_B at the CoM (N m, N)
        ("has_ws", "f8"),  # 1.0 with a force sensor, else 0.0 (W_s zeros)
        ("dW_c", "f8", (6,)),  # the last tick's allocation error ΔW_c = M λ − W (N m, N)
    ]
)
_REC = from_dtype(CONTROLLER_INPUT)
_ARR = types.float64[::1]
WRENCH_SIG = types.void(_REC, _ARR, _ARR, _ARR)
UPDATE_SIG = types.void(_REC, _ARR, _ARR, _ARR, _ARR)
ENERGY_SIG = types.float64(_REC, _ARR, _ARR)

_COMPILED: dict = {}


@inline_core
def input_arrays(inp):
    """(H, T, H_ref) of an input record as stack arrays (compiled code only).

    A record's fields are views whose strides numba reads at run time; the
    copies have fixed strides, which lets LLVM optimise a law that indexes
    them often.  Call it once at the top of a controller function."""
    H = local((4, 4))
    HD = local((4, 4))
    T = local(6)
    for a in range(4):
        for b in range(4):
            H[a, b] = inp.H[a, b]
            HD[a, b] = inp.H_ref[a, b]
    for a in range(6):
        T[a] = inp.T[a]
    return H, T, HD


def _compile(fn, sig, role):
    """``fn`` compiled to ``sig`` (once per function object), or a clear error."""
    if fn is None:
        return None
    if hasattr(fn, "py_func") and hasattr(fn, "signatures"):
        if any(tuple(s) == tuple(sig.args) for s in fn.signatures):
            return fn  # already compiled to this signature
        fn = fn.py_func
    key = (fn, role)
    out = _COMPILED.get(key)
    if out is None:
        try:
            with compiling():
                out = njit(sig, **JIT)(fn)
        except Exception as e:  # numba's typing errors are long: keep the first lines
            first = str(e).strip().splitlines()
            raise TypeError(
                f"controller function {getattr(fn, '__name__', fn)!r} ({role}) does not "
                f"compile to {role}{_SIG_TEXT[role]}: {' '.join(first[:3])[:400]}"
            ) from None
        _COMPILED[key] = out
    return out


_SIG_TEXT = {
    "wrench": "(inp, p, x, W) -> None",
    "update": "(inp, p, x, W, x_next) -> None",
    "potential": "(inp, p, x) -> float",
    "dissipation": "(inp, p, x) -> float",
}


# ------------------------------------------- inlined function sets (see the docstring)
class InlineType(types.Opaque):
    """The numba type of an :class:`Inline`: its key names the function set."""

    def __init__(self, key: str):
        self._key = key
        super().__init__(name=f"InlineController({key})")

    @property
    def key(self):
        return self._key


register_model(InlineType)(models.OpaqueModel)

#: key -> ControllerFunctions of the inlined sets (filled as they are compiled)
_INLINE: dict = {}


class Inline:
    """A function set the loop calls directly: passed where the loop takes the
    controller's functions; numba types it by ``key`` (see the docstring)."""

    __slots__ = ("key",)

    def __init__(self, key: str):
        self.key = key

    def __repr__(self) -> str:
        return f"Inline({self.key!r})"


@typeof_impl.register(Inline)
def _typeof_inline(val, c):
    return InlineType(val.key)


@unbox(InlineType)
def _unbox_inline(typ, obj, c):
    return NativeValue(c.context.get_constant_null(typ))


_INLINED_FNS: dict = {}


def _inlined(fns, role):
    """``role`` of the inlined set ``fns`` (an InlineType), as a function numba
    inlines into its caller's IR (a call between compiled functions would pass
    every array as ~7 words, counted references and all: the cost this avoids)."""
    key = (fns.key, role)
    f = _INLINED_FNS.get(key)
    if f is None:
        f = _INLINED_FNS[key] = inline_core(_compiled(fns, role).py_func)
    return f


def wrench_of(fns, inp, p, x, W):
    """The controller's wrench(inp, p, x, W) at a tick (compiled code only)."""


def stage_wrench_of(fns, inp, p, x, W):
    """The controller's wrench(inp, p, x, W) as the continuous law, at every
    integrator stage (compiled code only; inlined for an inlined set)."""


def update_of(fns, inp, p, x, W, x_next):
    """The controller's update(inp, p, x, W, x_next) (compiled code only)."""


def potential_of(fns, inp, p, x):
    """The controller's potential(inp, p, x) (compiled code only)."""


def dissipation_of(fns, inp, p, x):
    """The controller's dissipation(inp, p, x) at every integrator stage (compiled
    code only; inlined for an inlined set)."""


def _compiled(fns, role):
    """``role`` of the inlined set ``fns`` (an InlineType): its compiled function."""
    try:
        return getattr(_INLINE[fns.key], role)
    except KeyError:
        raise TypeError(
            f"no inlined controller {fns.key!r} in this process: compile its functions "
            "(compile_controller(..., inline=...)) before the loop that calls them"
        ) from None


# The calls at every integrator stage (stage_wrench_of, dissipation_of) of an
# inlined set are inlined at the IR level (the first overload of each, "always");
# a function-pointer call stays a call (the second).  numba asks both and takes
# the one that answers.  The once-a-tick calls (wrench_of, update_of,
# potential_of) call the set's compiled functions, as a function pointer would:
# once a tick the call costs nothing measurable, and each inlined copy of the law
# costs seconds of first compile.  (IR-inlined into the loop's tick, whose early
# return they follow, numba 0.68 also miscompiled the run's bookkeeping: the
# vehicles' stop tick was lost, every log row got the last time.)  phuav._jit
# types the "always" overloads without compiling them first (TYPED_ONLY_OVERLOADS).


@overload(stage_wrench_of, inline="always", jit_options=JIT)
def _ov_stage_wrench_inlined(fns, inp, p, x, W):
    if isinstance(fns, InlineType):
        f = _inlined(fns, "wrench")
        return lambda fns, inp, p, x, W: f(inp, p, x, W)
    return None


@overload(stage_wrench_of, jit_options=JIT)
def _ov_stage_wrench(fns, inp, p, x, W):
    if isinstance(fns, InlineType):
        return None
    return lambda fns, inp, p, x, W: fns[0][0](inp, p, x, W)


@overload(wrench_of, jit_options=JIT)
def _ov_wrench(fns, inp, p, x, W):
    if isinstance(fns, InlineType):
        f = _compiled(fns, "wrench")
        return lambda fns, inp, p, x, W: f(inp, p, x, W)
    return lambda fns, inp, p, x, W: fns[0][0](inp, p, x, W)


@overload(update_of, jit_options=JIT)
def _ov_update(fns, inp, p, x, W, x_next):
    if isinstance(fns, InlineType):
        f = _compiled(fns, "update")
        return lambda fns, inp, p, x, W, x_next: f(inp, p, x, W, x_next)
    return lambda fns, inp, p, x, W, x_next: fns[1][0](inp, p, x, W, x_next)


@overload(potential_of, jit_options=JIT)
def _ov_potential(fns, inp, p, x):
    if isinstance(fns, InlineType):
        f = _compiled(fns, "potential")
        return lambda fns, inp, p, x: f(inp, p, x)
    return lambda fns, inp, p, x: fns[2][0](inp, p, x)


@overload(dissipation_of, inline="always", jit_options=JIT)
def _ov_dissipation_inlined(fns, inp, p, x):
    if isinstance(fns, InlineType):
        f = _inlined(fns, "dissipation")
        return lambda fns, inp, p, x: f(inp, p, x)
    return None


@overload(dissipation_of, jit_options=JIT)
def _ov_dissipation(fns, inp, p, x):
    if isinstance(fns, InlineType):
        return None
    return lambda fns, inp, p, x: fns[2][1](inp, p, x)


def _keep_state(inp, p, x, W, x_next):
    for i in range(x.shape[0]):
        x_next[i] = x[i]


def _zero_energy(inp, p, x):
    return 0.0


_KEEP_STATE = None
_ZERO = None


def _defaults():
    global _KEEP_STATE, _ZERO
    if _KEEP_STATE is None:
        with compiling():
            _KEEP_STATE = njit(UPDATE_SIG, **JIT)(_keep_state)
            _ZERO = njit(ENERGY_SIG, **JIT)(_zero_energy)
    return _KEEP_STATE, _ZERO


@dataclass(frozen=True)
class ControllerFunctions:
    """A controller's compiled functions (see the module docstring).

    ``has_energy`` is True when ``potential`` and ``dissipation`` were given:
    only then is the closed-loop energy balance computed.
    """

    wrench: object
    update: object
    potential: object
    dissipation: object
    has_energy: bool
    inline: str | None = None

    def __post_init__(self):
        if self.inline is not None:
            _INLINE[self.inline] = self
            object.__setattr__(self, "_tuple", Inline(self.inline))
            return
        w, u, v, d = (_address_of(f) for f in (self.wrench, self.update, self.potential,
                                               self.dissipation))  # fmt: skip
        object.__setattr__(self, "_tuple", ((w,), (u,), (v, d)))

    def as_tuple(self):
        """What the compiled loop receives: ``((wrench,), (update,), (potential,
        dissipation))``, each a first-class function whose address was looked up
        once (grouped by signature, numba types each group as a tuple of
        function pointers; a tuple of different dispatchers would be typed by the
        dispatchers themselves, compiling the loop once per controller and
        missing numba's cache in every new process); or, for an inlined set, its
        :class:`Inline` (see the module docstring)."""
        return self._tuple


def _address_of(dispatcher):
    """The compiled function as numba's first-class function object with its
    address resolved now (a bare dispatcher costs ~30 µs of look-ups at every
    call of a compiled function it is passed to)."""
    from numba.core.types.function_type import CompileResultWAP

    (sig,) = dispatcher.signatures
    with compiling():
        return CompileResultWAP(dispatcher.overloads[sig])


def compile_controller(wrench, update=None, potential=None, dissipation=None, *, inline=None):
    """Compile a controller's functions (plain Python with the module's signatures).

    ``update`` defaults to keeping the state; give ``potential`` and
    ``dissipation`` together, or neither.  ``inline`` (a key, for phuav's own
    function sets only: see the module docstring) has the loop call them
    directly, in a copy of the loop compiled for them.
    """
    if (potential is None) != (dissipation is None):
        raise ValueError(
            "give a controller's potential and dissipation together (the closed-loop "
            "energy balance needs both), or neither"
        )
    if wrench is None:
        raise ValueError("a controller needs a wrench function wrench(inp, p, x, W)")
    keep, zero = _defaults()
    return ControllerFunctions(
        wrench=_compile(wrench, WRENCH_SIG, "wrench"),
        update=_compile(update, UPDATE_SIG, "update") or keep,
        potential=_compile(potential, ENERGY_SIG, "potential") or zero,
        dissipation=_compile(dissipation, ENERGY_SIG, "dissipation") or zero,
        has_energy=potential is not None,
        inline=inline,
    )


def _vector(name, value, size=None):
    a = np.ascontiguousarray(np.asarray(value, dtype=np.float64).ravel())
    if not np.all(np.isfinite(a)):
        raise ValueError(f"controller {name} must be finite; got {value!r}")
    if size is not None and a.shape != (size,):
        raise ValueError(f"controller {name} must have {size} values; got {a.size}")
    return a


@dataclass(frozen=True, eq=False)
class ControllerSpec:
    """What the simulator needs of a compiled controller, for one vehicle.

    functions : :class:`ControllerFunctions`.
    params : (P,) the packed parameters ``p``.
    state_names : names of the state's entries (log columns ``ctrl_<name>``).
    x0 : (n_x,) the initial state (default zeros).
    gravity_mass : kg, the mass m̂ whose weight the law compensates (0 if it does
        not): the closed-loop energy is ``½ Pᵀ I⁻¹ P + V_c + (m − m̂) g z``.
    H_B_CS : (4, 4) the point whose error the run's statistics report (the
        centre of stiffness; the body frame by default).
    name : label.
    """

    functions: ControllerFunctions
    params: np.ndarray
    state_names: tuple[str, ...] = ()
    x0: np.ndarray | None = None
    gravity_mass: float = 0.0
    H_B_CS: np.ndarray = field(default_factory=lambda: np.eye(4))
    name: str = "controller"

    def __post_init__(self):
        object.__setattr__(self, "params", _vector("params", self.params))
        names = tuple(str(s) for s in self.state_names)
        object.__setattr__(self, "state_names", names)
        x0 = np.zeros(len(names)) if self.x0 is None else _vector("x0", self.x0, len(names))
        object.__setattr__(self, "x0", x0)
        m = float(self.gravity_mass)
        if not (np.isfinite(m) and m >= 0):
            raise ValueError(f"controller gravity_mass must be a finite mass >= 0 kg; got {m}")
        object.__setattr__(self, "gravity_mass", m)
        H = np.asarray(self.H_B_CS, dtype=np.float64)
        if H.shape != (4, 4) or not np.all(np.isfinite(H)):
            raise ValueError(f"controller H_B_CS must be a finite (4, 4) pose; got {H.shape}")
        object.__setattr__(self, "H_B_CS", H)

    @property
    def n_state(self) -> int:
        return len(self.state_names)


def controller_spec(controller) -> ControllerSpec | None:
    """The :class:`ControllerSpec` of a compiled controller, or None for a Python one.

    A compiled controller is a :class:`ControllerSpec` or an object whose
    ``compiled()`` method returns one (EBPBC, SplitPD, a user's class).
    """
    if isinstance(controller, ControllerSpec):
        return controller
    make = getattr(controller, "compiled", None)
    if callable(make):
        spec = make()
        if not isinstance(spec, ControllerSpec):
            raise TypeError(
                f"{type(controller).__name__}.compiled() must return a phuav ControllerSpec; "
                f"got {type(spec).__name__}"
            )
        return spec
    return None


class PythonController:
    """A controller evaluated in Python at every tick, between the compiled halves.

    Wraps an object with ``control(inp, x) -> (W, x_next)``, batched over the
    vehicles (``inp`` a (N,) :data:`CONTROLLER_INPUT` array, ``x`` (N, n_x)), or
    the three-argument form ``wrench(H_IB, T_B, H_ID) -> (N, 6)`` (no state).
    ``state_names`` (attribute of the wrapped object, optional) names its state.
    """

    def __init__(self, obj):
        self.obj = obj
        if callable(getattr(obj, "control", None)):
            self._full = True
        elif callable(getattr(obj, "wrench", None)):
            self._full = False
        else:
            raise TypeError(
                "controller must be a compiled controller (EBPBC, SplitPD, a ControllerSpec "
                "or an object with compiled()), or a Python object with control(inp, x) -> "
                "(W, x_next) or wrench(H_IB, T_B, H_ID) -> (N, 6)"
            )
        self.state_names = tuple(getattr(obj, "state_names", ()) if self._full else ())
        x0 = getattr(obj, "x0", None) if self._full else None
        self.x0 = (
            np.zeros(len(self.state_names))
            if x0 is None
            else _vector("x0", x0, len(self.state_names))
        )
        self.H_B_CS = np.asarray(getattr(obj, "H_B_CS", np.eye(4)), dtype=np.float64)

    def __call__(self, inp, x, N):
        """(W (N, 6), x_next (N, n_x)) for the tick's inputs ``inp`` (N,)."""
        if self._full:
            out = self.obj.control(inp.copy(), x.copy())  # its own copies: it may keep them
            try:
                W, x_next = out
            except (TypeError, ValueError):
                raise ValueError(
                    "controller.control(inp, x) must return (W, x_next): the body wrench "
                    "(N, 6) and the next state (N, n_x)"
                ) from None
        else:
            W = self.obj.wrench(inp["H"].copy(), inp["T"].copy(), inp["H_ref"].copy())
            x_next = x
        W = _real_array("the controller's wrench", W, (N, 6))
        x_next = _real_array("the controller's next state", x_next, x.shape)
        return W, x_next


def _real_array(what, value, shape):
    a = np.asarray(value)
    if np.iscomplexobj(a):
        raise TypeError(f"{what} must be real; got complex values (dtype {a.dtype})")
    try:
        return np.broadcast_to(a.astype(np.float64, copy=False), shape)
    except ValueError:
        raise ValueError(
            f"{what} must have shape {shape} (or broadcast to it); got shape {a.shape}"
        ) from None
