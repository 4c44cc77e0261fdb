"""The closed-loop simulator: vehicle, controller, environment, sensing, timing.

A run alternates, at the controller rate (default 100 Hz, zero-order hold):

1. the estimator turns the true state into what the controller sees
   (:mod:`phuav.model.sensing`);
2. the controller returns the desired body wrench W_des and its next state
   (the interface of :mod:`phuav.control.interface`: compiled functions, or
   a Python object);
3. the allocation clips ``λ = M⁺ W_des`` to the thrust limits (or, with
   ``allocation="priority"``, solves the torque-first bounded least squares)
   and reports ΔW_c (Remark 3); rotor speed commands ``√(λ/k_f)`` are held;
4. the compiled kernel advances the physics by whole RKMK4 steps (default
   1 ms) with motor lag, the wall and the wind at every stage.

The loop is compiled (:mod:`phuav.sim.loop`).  With a compiled controller
(EB-PBC, SplitPD or a user's, :mod:`phuav.control.interface`), a set-point
known in advance (a pose or a :class:`~phuav.model.reference.Schedule`) and
no Python environment, the whole loop runs compiled, a block of ticks per
call, vehicles in parallel.  A Python controller, a reference given as a
function of time or an ``Environment(external=...)`` is called from Python at
every tick between the same compiled parts of the tick, so both give the
same numbers.

With ``ideal=True`` the controller's compiled law is evaluated inside the
kernel at every integrator stage on the true state: no hold, no motor lag, no
limits.

The vehicles of a batch are independent: one whose state diverges stops at
the tick that finds it (its statistics and log end there, later log rows
repeat its last one), and the run ends when every vehicle has stopped.

Energy bookkeeping (J), checked by the tests: for a controller that declares
its potential and dissipation (EB-PBC, SplitPD with isotropic attitude gain) ::

    H_cl + V_wall + E_damp + E_contact − E_wind − E_mismatch − E_ext − E_ref = const

with ``H_cl = ½ Pᵀ I⁻¹ P + H_p + (m − m̂) g z`` (the last term is zero unless
the controller's mass m̂ differs from the vehicle's), ``E_ref`` the energy
injected by moving the set-point (H_p jumps at the ticks where Ψ_D moves), and
the others the kernel's integrals (:mod:`phuav.sim.kernel`); ``E_mismatch``
holds all of ∫ Tᵀ (W_act − W_cl) dt, and its part due to the allocation's
clipping alone, ∫ Tᵀ ΔW_c dt, is reported as ``E_saturation``.  For any controller
the physical balance ``H − E_act − E_wind − E_ext + E_wall_work = const``
holds too.
"""

from __future__ import annotations

import functools
import operator
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from phuav.control.interface import (
    CONTROLLER_INPUT,
    ControllerSpec,
    PythonController,
    compile_controller,
    controller_spec,
)
from phuav.lie import se3
from phuav.model.constants import GRAVITY
from phuav.model.environment import CONTACT_SIZE, E_SIZE, Environment, GustState, SensorState
from phuav.model.reference import Schedule
from phuav.model.sensing import PAST, Estimator, Sensing, Timing
from phuav.model.vehicle import (
    ALLOCATIONS,
    Multirotor,
    allocation_rows,
    check_allocation_mode,
    per_vehicle,
    torque_weight,
)
from phuav.sim import kernel as K
from phuav.sim import loop as L
from phuav.sim.results import Result, RunStats, energy_constants

__all__ = ["Session", "Simulator", "simulate_closed_loop", "vehicle_stream", "vehicle_streams"]

Reference = Callable[[float], np.ndarray]


def _null_wrench(inp, p, x, W):
    for i in range(6):
        W[i] = 0.0


@functools.cache
def _null_functions():
    """The function tuple a Python controller's loop carries (never called)."""
    return compile_controller(_null_wrench)


def _controller_specs(controller, N):
    """(specs, None) for compiled controllers (one per vehicle), or (None, PythonController)."""
    if isinstance(controller, (list, tuple)):
        cs = list(controller)
        if len(cs) == 1:
            cs = cs * N
        if len(cs) != N:
            raise ValueError(f"got {len(cs)} controllers for a batch of {N} vehicles")
        specs = [controller_spec(c) for c in cs]
        if any(s is None for s in specs):
            raise ValueError(
                "a controller list must hold one compiled controller per vehicle (EBPBC, "
                "SplitPD, a ControllerSpec); a Python controller is given once, batched"
            )
        first = specs[0]
        for s in specs[1:]:
            if s.functions is not first.functions:
                raise ValueError(
                    "the controllers of a batch must be of one kind (the same compiled "
                    f"functions); got {first.name!r} and {s.name!r}"
                )
            if s.params.shape != first.params.shape or s.n_state != first.n_state:
                raise ValueError(
                    "the controllers of a batch must have parameters and states of one size; "
                    f"got {first.params.size}/{s.params.size} parameters and "
                    f"{first.n_state}/{s.n_state} states"
                )
        return specs, None
    spec = controller_spec(controller)
    if spec is not None:
        return [spec] * N, None
    return None, PythonController(controller)


@dataclass
class Simulator:
    """Closed-loop simulation of one or N vehicles stepped in one call.

    Parameters
    ----------
    vehicle : a :class:`Multirotor`, or a sequence of them (a batch; same rotor count).
    controller : a compiled controller (:class:`~phuav.control.ebpbc.EBPBC`,
        :class:`~phuav.control.splitpd.SplitPD`, a
        :class:`~phuav.control.interface.ControllerSpec` or an object with
        ``compiled()``), a sequence of them of one kind (one per vehicle), or a
        Python controller: an object with ``control(inp, x) -> (W, x_next)`` or
        ``wrench(H_IB, T_B, H_ID) -> (N, 6)``, called once per tick for the batch.
    reference : the desired pose H^I_D, a (4, 4) array or a function of time
        returning (4, 4) or (N, 4, 4).
    environment : wall, wind and user wrench (:class:`Environment`).
    timing, sensing : see :mod:`phuav.model.sensing`.
    ideal : evaluate the compiled controller's law continuously, perfect actuation.
    n : batch size when a single vehicle and controller are given.
    allocation_model : the vehicle the flight stack believes it flies (its M
        and thrust limits are used by the allocation), default the vehicle
        itself; a nominal model here and a perturbed ``vehicle`` simulate
        model uncertainty (Remark 3).
    allocation : "clip" (the paper's: M⁺ W clipped rotor by rotor),
        "priority" (torque first, box-constrained least squares; docs/model.md §2.4)
        or "priority-force" (the same, force first).
    gravity : m/s², default the controller's ``g`` if it has one, else
        :data:`~phuav.model.constants.GRAVITY`.
    seed : seeds every random stream (gusts, sensor noise): a whole number >= 0,
        or one per vehicle.  Each vehicle has its own streams
        (:func:`vehicle_streams`): with one seed s, vehicle i's come from
        (s, i); with one seed per vehicle, vehicle i's from (seed[i], 0), so a
        batch gives each vehicle the numbers it gets alone with its seed, bit for
        bit, whatever the batch size and its neighbours.
    """

    vehicle: Multirotor | Sequence[Multirotor]
    controller: object
    reference: Reference | np.ndarray = field(default_factory=lambda: np.eye(4))
    environment: Environment = field(default_factory=Environment)
    timing: Timing = field(default_factory=Timing)
    sensing: Sensing = field(default_factory=Sensing)
    ideal: bool = False
    n: int | None = None
    allocation_model: Multirotor | None = None
    gravity: float | None = None
    seed: int | Sequence[int] = 0
    parallel: bool | None = None
    allocation: str = "clip"

    def __post_init__(self):
        vs = [self.vehicle] if isinstance(self.vehicle, Multirotor) else list(self.vehicle)
        cs = self.controller if isinstance(self.controller, (list, tuple)) else None
        if self.n is not None and (
            isinstance(self.n, bool) or not float(self.n).is_integer() or self.n < 1
        ):
            raise ValueError(f"n (the batch size) must be a whole number >= 1; got {self.n!r}")
        N = max(len(vs), len(cs) if cs else 1, int(self.n or 1))
        if len(vs) == 1:
            vs = vs * N
        if len(vs) != N:
            raise ValueError(f"got {len(vs)} vehicles for a batch of {N}")
        self.vehicles = vs
        self.N = N
        # the compiled loop sizes its rotor arrays by the first vehicle: every
        # model it is given must have that many rotors
        nr = vs[0].n_rotors
        for label, m in [(f"vehicle {i}", v) for i, v in enumerate(vs)] + [
            ("allocation_model", self.allocation_model)
        ]:
            if m is not None and m.n_rotors != nr:
                raise ValueError(
                    f"{label} has {m.n_rotors} rotors, vehicle 0 has {nr}: a batch and its "
                    "allocation model must have the same rotors; use one rotor count"
                )
        check_allocation_mode(self.allocation, vs[0].n_rotors)
        self._seeds = _vehicle_seeds(self.seed, N)
        self._specs, self._python = _controller_specs(self.controller, N)
        if self.ideal and self._specs is None:
            raise ValueError(
                "ideal=True evaluates the controller's law inside the compiled integrator; it "
                "needs a compiled controller (a Python controller runs with the zero-order hold)"
            )
        if not isinstance(self.environment, Environment):
            raise TypeError("environment must be a phuav.Environment")

    # ---------------------------------------------------------- helpers
    def _reference(self, t: float) -> np.ndarray:
        r = self.reference(t) if callable(self.reference) else self.reference
        r = np.asarray(r, dtype=np.float64)
        return np.broadcast_to(r, (self.N, 4, 4))

    def _references(self, times: np.ndarray):
        """Set-points known before the run as a :class:`~phuav.sim.loop.Refs`: poses
        (K+1, 1, 4, 4) (one per tick) or (1, 1 or N, 4, 4) (constant), with their
        twists and rates (·, ·, 12); None for a function of time."""
        r = self.reference
        if isinstance(r, Schedule):
            H = np.ascontiguousarray(np.asarray(r.poses(times), dtype=np.float64)[:, None])
            tw = np.ascontiguousarray(r.twists(times)[:, None])
            return L.Refs(H, tw)
        if callable(r):
            return None
        R = se3.check_pose(np.asarray(r, dtype=np.float64), "reference")
        if R.ndim == 3 and R.shape[0] == 1:
            R = R[0]
        if R.ndim == 2:
            return L.Refs(np.ascontiguousarray(R[None, None]), np.zeros((1, 1, 12)))
        if R.shape != (self.N, 4, 4):
            raise ValueError(
                f"reference must be one pose (4, 4) or one per vehicle ({self.N}, 4, 4); "
                f"got shape {R.shape}"
            )
        return L.Refs(np.ascontiguousarray(R[None]), np.zeros((1, self.N, 12)))

    def _reference_at(self, t: float) -> L.Refs:
        """The set-point of a reference given as a function of time, at t.

        Its twist is its ``twists(t)`` if it has that method (as a Schedule
        does), else zero: a bare function of time gives a pose only."""
        r = self.reference
        H = np.array(np.broadcast_to(self._reference(t), (self.N, 4, 4)), order="C")[None]
        tw_fn = getattr(r, "twists", None)
        tw = np.zeros((1, self.N, 12))
        if callable(tw_fn):
            tw[:] = np.broadcast_to(np.asarray(tw_fn(t), dtype=np.float64), (self.N, 12))
        return L.Refs(H, tw)

    def run(
        self,
        duration: float,
        *,
        H0=None,
        T0=None,
        progress: Callable[[float], None] | None = None,
        log_every: int = 1,
        record: str = "full",
    ) -> Result:
        """Simulate ``duration`` seconds from pose H0 (N or 1, 4, 4) and twist T0.

        ``record="full"`` logs every ``log_every``-th controller tick;
        ``record="summary"`` logs only the first and last ticks and keeps the
        headline numbers (:class:`~phuav.sim.results.RunStats`, energy balance
        included) tick by tick, so that large batches fit in memory.

        Returns a :class:`Result`; a run whose state diverges stops at once
        with the reason and keeps what it logged.
        """
        if not (np.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be a positive number of seconds; got {duration}")
        if record not in ("full", "summary"):
            raise ValueError(f"record must be 'full' or 'summary'; got {record!r}")
        if not (float(log_every) == int(log_every) and int(log_every) >= 1):
            raise ValueError(f"log_every must be a whole number >= 1; got {log_every}")
        dt_c = self.timing.control_dt
        n_ticks = int(round(duration / dt_c))
        if n_ticks < 1:
            raise ValueError(
                f"duration = {duration:g} s is shorter than one controller tick ({dt_c:g} s): "
                "a run needs at least one; lengthen it"
            )
        r = self._prepare(n_ticks, H0, T0, int(log_every), record == "summary")
        if r.est.delay >= n_ticks:
            raise ValueError(
                f"sensing.latency = {self.sensing.latency:g} s is not shorter than the run "
                f"({duration:g} s): the controller would never see the vehicle; lower it"
            )
        N, bt, pr, gp, lg, fn_tuple = r.N, r.bt, r.pr, r.gp, r.lg, r.fn_tuple
        S, times, refs, pyc, ext = bt.S, r.times, r.refs, self._python, self.environment.external
        fused = r.compiled and ext is None and refs is not None
        if fused:
            par = self.parallel if self.parallel is not None else N >= 2
            run_block = L.run_block_parallel if par else L.run_block_serial
        # ticks per call: bounded by the noise drawn ahead (~128 MB; each vehicle's
        # generators are called once per block, so a large batch wants long blocks)
        # and by the work between progress reports (~2e7 vehicle-steps)
        per_tick = max(1, r.n_kinds * 3 * N)
        block = min(
            n_ticks + 1,
            max(1, 16_000_000 // per_tick),
            max(1, 20_000_000 // (N * self.timing.substeps)),
        )
        try:
            k0 = 0
            while k0 <= n_ticks:
                k1 = min(n_ticks + 1, k0 + block)
                noise = r.draw(k1 - k0)
                if fused:
                    run_block(k0, k1, refs, noise, bt, pr, fn_tuple, gp, lg)
                    if progress is not None:
                        progress(min(k1, n_ticks) * dt_c)
                else:
                    for k in range(k0, k1):
                        t = times[k]
                        if refs is not None:
                            kr = k if refs.H.shape[0] > 1 else 0
                            ref = L.Refs(refs.H[kr][None], refs.tw[kr][None])
                        else:
                            ref = self._reference_at(t)
                        L.begin_serial(k, k - k0, ref, noise, bt, pr, fn_tuple, gp)
                        if r.compiled:
                            L.law_serial(bt, pr, fn_tuple, gp)
                        else:
                            W, x_next = pyc(bt.inp[:, 0], bt.x, N)
                            bt.W[:] = W
                            bt.x[:] = x_next
                        if ext is not None:
                            bt.ext[:] = np.broadcast_to(
                                ext.wrench(t, bt.H.copy(), bt.Tt.copy()), (N, 6)
                            )
                        L.end_serial(k, k - k0, noise, bt, pr, fn_tuple, gp, lg)
                        if progress is not None and k < n_ticks:
                            progress(t + dt_c)
                        if np.all(S[:, L.S.stop] >= 0):
                            break
                if np.all(S[:, L.S.stop] >= 0):
                    break
                k0 = k1
        finally:
            L.release()  # the drivers let go of this run's arrays
        return self._finish(r, duration)

    def start(self, *, H0=None, T0=None, threads: int | None = None) -> Session:
        """A :class:`Session`: this simulation advanced a few ticks at a time,
        stopping between each tick's measurement and its law (where a policy
        acts: the Gymnasium environments of :mod:`phuav.bridges.gym` drive one).

        Needs a compiled controller, a fixed set-point (one pose, or one per
        vehicle; :meth:`Session.set_reference` moves it) and no
        ``Environment(external=...)``.  ``threads``: the vehicles are split over
        that many threads at each step (default ``numba.get_num_threads()``,
        1 for a single vehicle).
        """
        if self._specs is None:
            raise ValueError(
                "Simulator.start needs a compiled controller (EBPBC, SplitPD, a ControllerSpec); "
                "a Python controller runs with Simulator.run"
            )
        if self.environment.external is not None:
            raise ValueError(
                "Simulator.start cannot call a Python Environment(external=...) between ticks; "
                "give the wrench as a controller input or use Simulator.run"
            )
        ref = self.reference
        moving = len(ref.keyframes) > 1 if isinstance(ref, Schedule) else callable(ref)
        if moving:
            raise ValueError(
                "Simulator.start takes a fixed set-point (one pose, one per vehicle, or a "
                "Schedule of one keyframe); move it between steps with Session.set_reference"
            )
        return Session(self, H0, T0, threads)

    # ------------------------------------------------------ run internals
    def _prepare(self, n_ticks, H0, T0, log_every, summary_only, session=False) -> _Run:
        """Everything a run holds before its first tick: the packed parameters,
        the state, the random streams, the log (one implementation for
        :meth:`run` and :class:`Session`; a session has no end, so no tick times,
        and its set-points are one writable pose per vehicle)."""
        N = self.N
        tm = self.timing
        dt_c = tm.control_dt
        if self.gravity is not None:
            g = float(self.gravity)
        else:
            g = float(getattr(self.controller, "g", GRAVITY))
        veh, rot = K.pack_vehicles(self.vehicles, g)
        I6 = per_vehicle(self.vehicles, lambda v: v.inertia)
        H, P = _initial_state(H0, T0, I6)
        am = self.vehicles if self.allocation_model is None else [self.allocation_model] * N
        alm = allocation_rows(
            per_vehicle(am, lambda v: v.allocation_matrix),
            per_vehicle(am, lambda v: v.allocation_pinv),
            per_vehicle(am, lambda v: v.thrust_min),
            per_vehicle(am, lambda v: v.thrust_max),
        )
        nr = rot.shape[1]
        specs, pyc = self._specs, self._python
        compiled = specs is not None
        if compiled:
            fns = specs[0].functions
            p_ctrl = per_vehicle(specs, lambda s: s.params)
            x = per_vehicle(specs, lambda s: s.x0)
            cm = per_vehicle(specs, _meta_row)
            state_names = specs[0].state_names
            has_energy = fns.has_energy
        else:
            fns = _null_functions()
            p_ctrl = np.zeros((N, 1))
            x = np.array(np.broadcast_to(pyc.x0, (N, pyc.x0.size)), order="C")
            meta = np.zeros(L.CTRL_META.size)
            meta[L.CTRL_META.slice("H_B_CS")] = pyc.H_B_CS.ravel()
            cm = np.array(np.broadcast_to(meta, (N, meta.size)), order="C")
            state_names = pyc.state_names
            has_energy = False
        env = np.broadcast_to(self.environment.params(), (N, E_SIZE)).copy()
        env0 = env.copy()  # the loop withdraws a wall at its `until`: keep the start
        gens = [_LazyStreams(self._seeds, j) for j in range(len(_STREAMS))]
        gust = GustState(self.environment.wind, N, dt_c, gens[0])
        fsensor = SensorState(self.environment.wall, N, dt_c, gens[2])
        est = Estimator(self.sensing, dt_c, gens[1])

        # the loop's settings (phuav.sim.loop.SETTINGS)
        gp = np.zeros(L.SETTINGS.size)
        G, gs = L.G, L.SETTINGS.slice
        gp[G.dt_c] = dt_c
        gp[G.h] = tm.physics_dt
        gp[G.nsub] = tm.substeps
        gp[G.nticks] = n_ticks
        gp[G.log_every] = log_every
        gp[G.summary] = summary_only
        gp[G.ideal] = self.ideal
        gp[G.stage] = compiled
        gp[G.energy] = has_energy
        gp[G.delay] = est.delay
        gp[gs("sig")] = est.sig
        streams = [] if self.ideal else [est]  # the ideal loop measures nothing
        gp[gs("nz_est")] = -1.0 if self.ideal else est.slots
        ke = 0 if self.ideal else est.n_kinds
        gp[gs("wind_mean")] = gust.mean
        gp[G.gust_a] = gust.a
        gp[G.gust_b] = gust.b
        gp[G.nz_gust] = ke if gust.active else -1.0
        streams.append(gust)
        gp[gs("sensor_bias")] = fsensor.bias
        gp[gs("sensor_sig")] = fsensor.sig
        sl = fsensor.slots
        gp[gs("nz_sensor")] = np.where(sl >= 0, sl + ke + gust.n_kinds, -1.0)
        gp[G.sensor_alpha] = fsensor.alpha
        gp[G.has_ws] = self.environment.wall is not None
        gp[G.allocation] = ALLOCATIONS.index(self.allocation)
        gp[G.torque_weight] = torque_weight(self.allocation)
        streams.append(fsensor)
        obs = self.sensing.observer
        if obs is not None:  # the external-wrench observer (model.sensing.WrenchObserver)
            obs.check_rate(dt_c)
            gp[G.obs] = 1.0
            gp[gs("obs_gain")] = obs.gain
            gp[G.obs_ws] = obs.as_sensed

        # state
        S = np.zeros((N, L.STATE.size))
        S[:, L.S.fail] = np.nan
        S[:, L.S.stop] = -1.0
        S[:, L.S.log_k] = -1.0
        S[:, L.STATE.slice("gust")] = gust.u
        # a keyframed set-point settles after its last move
        ref = self.reference
        t_from = float(ref.keyframes[-1].t) if isinstance(ref, Schedule) else 0.0
        stats = RunStats(N, nr, dt_c, t_from=t_from)
        n_x = x.shape[1]
        bt = L.Batch(
            H=H, P=P, wr=np.zeros((N, nr)), acc=np.zeros((N, K.ACC_SIZE)),
            held=np.zeros((N, K.HELD.size)), contact=np.zeros((N, CONTACT_SIZE)),
            status=np.zeros(N, dtype=np.int64), Tt=np.zeros((N, 6)), W=np.zeros((N, 6)),
            ext=np.zeros((N, 6)), Y=np.zeros((N, L.TICK.size)),
            Yr=np.zeros((N, L.ROTOR_TICK.size, nr)), S=S, ST=stats.rows,
            sat_time=stats.sat_time, buf=np.zeros((N, est.delay + 1, PAST.size)), x=x,
            xn=x.copy(), inp=np.zeros((N, 2), dtype=CONTROLLER_INPUT),
        )  # fmt: skip
        pr = L.Params(rot=rot, veh=veh, alm=alm, env=env, p=p_ctrl, cm=cm)
        n_log = 2 if summary_only else n_ticks // log_every + 2
        row_bytes = (L.LOG.size + L.ROTOR_TICK.size * nr + n_x) * 8
        _check_log_fits(n_log * N * row_bytes, N, n_ticks, log_every)
        lg = L.Logs(
            np.zeros((n_log, N, L.LOG.size)),
            np.zeros((n_log, N, L.ROTOR_TICK.size, nr)),
            np.zeros((n_log, N, n_x)),
        )
        if session:
            times = None
            refs = self._references(np.zeros(1))
            refs = L.Refs(np.array(np.broadcast_to(refs.H, (1, N, 4, 4)), order="C"),
                          np.zeros((1, N, 12)))  # fmt: skip
        else:
            times = np.arange(n_ticks + 1) * dt_c
            refs = self._references(times)
        return _Run(
            N=N, n_ticks=n_ticks, bt=bt, pr=pr, gp=gp, lg=lg, fn_tuple=fns.as_tuple(),
            streams=streams, n_kinds=sum(st.n_kinds for st in streams), est=est, stats=stats,
            times=times, refs=refs, I6=I6, veh=veh, env0=env0, cm=cm, compiled=compiled,
            has_energy=has_energy, state_names=state_names, log_every=log_every,
            summary_only=summary_only, gust=gust, restart_rngs=gens[3],
        )  # fmt: skip

    def _finish(self, r: _Run, duration: float) -> Result:
        """The :class:`Result` of a run that has ended (or stopped)."""
        N, bt, S = r.N, r.bt, r.bt.S
        series = _series(r.lg, S, r.times, r.log_every, r.summary_only)
        series["pwm"] = self.vehicles[0].pwm.percent(
            series.pop("w_cmd"),
            per_vehicle(self.vehicles, lambda v: v.omega_idle),
            per_vehicle(self.vehicles, lambda v: v.omega_max),
        )
        Hp = series.pop("H_p")  # the loop's controller potential at each logged tick
        obs = self.sensing.observer
        if obs is None:
            series.pop("W_est")  # no observer: no W_est columns
        cm = r.cm
        H_B_CS = cm[:, L.CTRL_META.slice("H_B_CS")].reshape(N, 4, 4) if r.compiled else None
        return Result.from_series(
            series,
            stats=r.stats,
            status=bt.status,
            fail_time=S[:, L.S.fail].copy(),
            vehicles=self.vehicles,
            consts=energy_constants(r.veh, r.env0, cm[:, L.CM.m_hat], r.has_energy, H_B_CS),
            potential=Hp if r.has_energy else None,
            meta={
                "ideal": self.ideal,
                "timing": {
                    "physics_dt": self.timing.physics_dt,
                    "control_rate": self.timing.control_rate,
                },
                "seed": self.seed,
                "N": N,
                "duration": duration,
                "controller": self._specs[0].name if r.compiled else type(self.controller).__name__,
                "controller_state": list(r.state_names),
                "observer": None
                if obs is None
                else {"gain": list(obs.gain), "as_sensed": obs.as_sensed},
            },
        )


@dataclass
class _Run:
    """What a run holds between its ticks (:meth:`Simulator._prepare`)."""

    N: int
    n_ticks: int
    bt: L.Batch
    pr: L.Params
    gp: np.ndarray
    lg: L.Logs
    fn_tuple: tuple
    streams: list
    n_kinds: int
    est: Estimator
    stats: RunStats
    times: np.ndarray | None
    refs: L.Refs | None
    I6: np.ndarray
    veh: np.ndarray
    env0: np.ndarray
    cm: np.ndarray
    compiled: bool
    has_energy: bool
    state_names: tuple
    log_every: int
    summary_only: bool
    gust: GustState
    restart_rngs: list

    def draw(self, n: int) -> np.ndarray:
        """The standard-normal draws of the next ``n`` ticks, (N, n, n_kinds, 3):
        each vehicle's stream of each kind of noise (estimate, gusts, wall
        sensor) draws, tick by tick, 3 numbers per noise that is on."""
        out = np.empty((self.N, n, self.n_kinds, 3))
        a = 0
        for st in self.streams:
            if st.n_kinds:
                b = a + st.n_kinds
                for i, g in enumerate(st.rngs):
                    out[i, :, a:b] = g.standard_normal((n, st.n_kinds, 3))
                a = b
        return out


#: The spawn key that marks a vehicle's seed sequence (vehicle i >= 1 of a run).
_VEHICLE_KEY = 0x7E41C1E


#: The streams of a vehicle, in the order of their spawn keys.
_STREAMS = ("wind", "sensing", "force", "restart")

#: Vehicles whose generators of one kind are made together (:class:`_LazyStreams`).
_CHUNK = 1024


def vehicle_stream(seed: int, index: int, j: int) -> np.random.Generator:
    """Generator ``j`` of vehicle ``index`` of a run seeded ``seed`` (``j`` in
    0 .. 3: its wind gusts, estimate noise, wall-sensor noise and a
    :class:`Session`'s restarts).

    The j-th child of ``SeedSequence(seed)`` for vehicle 0 (a single run's
    streams) and of ``SeedSequence(seed, spawn_key=(_VEHICLE_KEY, index))`` for
    the others, built directly (a child is the seed sequence whose spawn key is
    its parent's plus j): independent of the batch size and of the other vehicles.
    """
    key = _spawn_key(index, j)
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=key)))


def _spawn_key(index: int, j: int) -> tuple[int, ...]:
    """The spawn key of generator ``j`` of vehicle ``index`` (:func:`vehicle_stream`)."""
    return (int(j),) if not index else (_VEHICLE_KEY, int(index), int(j))


def vehicle_streams(seed: int, index: int) -> list[np.random.Generator]:
    """The four generators of vehicle ``index`` (:func:`vehicle_stream`)."""
    return [vehicle_stream(seed, index, j) for j in range(len(_STREAMS))]


# -- the same generators, many at once ---------------------------------------------
#
# numpy's SeedSequence turns its entropy (the seed's and the spawn key's 32-bit
# words) into a PCG64's 128-bit state and increment by a hash whose constants
# evolve the same way for every input (O'Neill's seed_seq, numpy's
# bit_generator.pyx: hashmix, mix, mix_entropy, generate_state).  Made one by one
# that is ~9 of the ~12 µs a vehicle's generator costs, a third of the setup of a
# 10 000-vehicle run with noise; here it is computed for a whole chunk of vehicles
# at once, as uint32 arrays, and each PCG64 is seeded with its words.  The
# generators are bit for bit :func:`vehicle_stream`'s (tests/test_streams.py
# compares them on random seeds and indices, the seeds' and keys' words
# included); only their ``bit_generator.seed_seq`` is a holder of those words, not
# a SeedSequence, so they cannot ``spawn`` (phuav never spawns from them).  On a
# big-endian machine the generators are made one by one, by numpy.

_SS_INIT_A, _SS_MULT_A = 0x43B0D7E5, 0x931E8875
_SS_INIT_B, _SS_MULT_B = 0x8B51F9DD, 0x58F38DED
_SS_MIX_L, _SS_MIX_R = 0xCA01F9DD, 0x4973F715
_M32 = 0xFFFFFFFF


def _words32(x: int) -> list[int]:
    """A whole number >= 0 as numpy's SeedSequence reads it: 32-bit words, low first."""
    out = [x & _M32]
    x >>= 32
    while x:
        out.append(x & _M32)
        x >>= 32
    return out


def _entropy(seed: int, index: int, j: int) -> list[int]:
    """The words ``SeedSequence(seed, spawn_key=key)`` mixes (:func:`vehicle_stream`'s
    key): the seed's, padded with zeros to the pool's 4 when there is a key, then
    the key's."""
    key = _spawn_key(index, j)
    run = _words32(seed)
    run += [0] * (4 - len(run))
    return run + [w for k in key for w in _words32(k)]


def _seed_states(entropy: np.ndarray) -> np.ndarray:
    """(M, L) uint32 entropy words -> (M, 4) uint64, each row what
    ``SeedSequence(...).generate_state(4, np.uint64)`` gives for it."""
    M, L = entropy.shape
    u = np.uint32
    hc = _SS_INIT_A

    def hashmix(v):
        nonlocal hc
        v = v ^ u(hc)
        hc = (hc * _SS_MULT_A) & _M32
        v = v * u(hc)
        return v ^ (v >> u(16))

    def mix(x, y):
        r = u(_SS_MIX_L) * x - u(_SS_MIX_R) * y
        return r ^ (r >> u(16))

    with np.errstate(over="ignore"):  # uint32 arithmetic wraps, as the C code's does
        pool = [hashmix(entropy[:, i] if i < L else np.zeros(M, u)) for i in range(4)]
        for src in range(4):
            for dst in range(4):
                if src != dst:
                    pool[dst] = mix(pool[dst], hashmix(pool[src]))
        for src in range(4, L):
            for dst in range(4):
                pool[dst] = mix(pool[dst], hashmix(entropy[:, src]))
        out = np.empty((M, 8), u)
        h = _SS_INIT_B
        for i in range(8):
            v = pool[i % 4] ^ u(h)
            h = (h * _SS_MULT_B) & _M32
            v = v * u(h)
            out[:, i] = v ^ (v >> u(16))
    return out.view(np.uint64)


class _SeedWords(np.random.bit_generator.ISeedSequence):
    """A PCG64's seed words, computed already (:func:`_seed_states`)."""

    __slots__ = ("words",)

    def __init__(self, words: np.ndarray):
        self.words = words

    def generate_state(self, n_words, dtype=np.uint32):
        if n_words != 4 or np.dtype(dtype) != np.uint64:  # PCG64 asks for exactly these
            raise ValueError("these seed words seed a PCG64 only")
        return self.words


def _streams_of(seeds, j: int) -> list[np.random.Generator]:
    """:func:`vehicle_stream` ``(s, k, j)`` for each ``(s, k)`` of ``seeds``, made at once."""
    if sys.byteorder != "little":  # the words' order was checked on little-endian only
        return [vehicle_stream(s, k, j) for s, k in seeds]
    rows = [_entropy(s, k, j) for s, k in seeds]
    out: list = [None] * len(rows)
    by_length: dict = {}
    for i, r in enumerate(rows):
        by_length.setdefault(len(r), []).append(i)
    for idx in by_length.values():
        states = _seed_states(np.array([rows[i] for i in idx], dtype=np.uint32))
        for i, w in zip(idx, states, strict=True):
            out[i] = np.random.Generator(np.random.PCG64(_SeedWords(w)))
    return out


class _LazyStreams:
    """Generator ``j`` of every vehicle, made on first use, a chunk of
    :data:`_CHUNK` vehicles at a time (~4 µs apiece: a batch without that noise
    never makes them)."""

    def __init__(self, seeds, j: int):
        self.seeds, self.j, self._made = seeds, j, {}

    def __len__(self) -> int:
        return len(self.seeds)

    def __getitem__(self, i: int) -> np.random.Generator:
        g = self._made.get(i)
        if g is None:
            n = len(self.seeds)
            i = operator.index(i)
            i += n if i < 0 else 0
            if not 0 <= i < n:
                raise IndexError(f"vehicle {i} of {n}")
            g = self._made.get(i)
        if g is None:
            a = i - i % _CHUNK
            b = min(a + _CHUNK, n)
            self._made.update(zip(range(a, b), _streams_of(self.seeds[a:b], self.j)))
            g = self._made[i]
        return g

    def __iter__(self):
        return (self[i] for i in range(len(self)))


def _vehicle_seeds(seed, N: int) -> list[tuple[int, int]]:
    """(seed, stream index) of each vehicle, or one clear error."""

    def whole(x):
        if isinstance(x, (bool, np.bool_)):
            return False
        if isinstance(x, (int, np.integer)):  # any size: no float() of a huge int
            return x >= 0
        return isinstance(x, (float, np.floating)) and float(x).is_integer() and x >= 0

    if whole(seed):
        return [(int(seed), i) for i in range(N)]
    if isinstance(seed, (list, tuple, np.ndarray)) and len(seed) == N and all(map(whole, seed)):
        return [(int(s), 0) for s in seed]
    raise ValueError(
        f"seed must be a whole number >= 0 or one per vehicle ({N} of them); got {seed!r}"
    )


#: A Session's run has no end of its own (its caller stops it, :meth:`Session.result`).
_ENDLESS = 2**52


class Session:
    """A simulation advanced step by step: :meth:`Simulator.start`.

    The session stops between a controller tick's measurement and its law.
    Between :meth:`step` calls its caller reads what the controller sees
    (:meth:`estimate`, :attr:`sensed_wrench`) and the truth (:attr:`H`,
    :attr:`twist`, ...), and may move the set-point (:meth:`set_reference`) or
    the controller's parameters (:meth:`set_params`, e.g. a wrench that a
    policy commands); both take effect at the next law, and the jump of the
    controller's potential they cause is booked in ``E_ref`` as for a moving
    keyframe.  :meth:`restart` starts vehicles again from a new state while the
    others go on (each vehicle counts its own ticks, ``ticks``); the random
    streams go on, so a session is reproducible from the simulator's seed and
    the sequence of calls.

    ``step(n)`` then ``result()`` from the start, without restarts, is
    ``Simulator.run(n · dt, record="summary")`` to the last bit (tested).
    """

    def __init__(self, sim: Simulator, H0, T0, threads: int | None):
        self.sim = sim
        r = sim._prepare(_ENDLESS, H0, T0, 1, True, session=True)
        self._r = r
        N = r.N
        bt = r.bt
        self.dt = sim.timing.control_dt
        self.N = N
        self.k = 0
        self._all = np.arange(N)
        self._restarted = False
        self._closed = False
        self._x0 = bt.x.copy()
        self._S0 = bt.S.copy()
        self._ST0 = bt.ST.copy()
        self._ahead = r.draw(0)  # noise drawn ahead, a chunk of ticks at a time (N, ·, ·, 3)
        if threads is None:
            import numba

            threads = numba.get_num_threads()
        threads = max(1, min(int(threads), N))
        self._pool = None
        if threads > 1:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(threads, thread_name_prefix="phuav-session")
        self._noise = self._take(1)  # tick 0's draws
        self._begin(np.arange(N))

    # ------------------------------------------------------------ stepping
    def _begin(self, idx):
        r = self._r
        L.session_begin(idx, self.k, r.refs, self._noise, r.bt, r.pr, r.fn_tuple, r.gp)

    def step(self, n: int = 1) -> None:
        """Advance every running vehicle by ``n`` controller ticks (law, allocation,
        physics, then the next tick's measurement)."""
        self._check_open()
        if isinstance(n, bool) or not float(n).is_integer() or n < 1:
            raise ValueError(f"n (ticks per step) must be a whole number >= 1; got {n!r}")
        n = int(n)
        r = self._r
        noise = np.concatenate([self._noise, self._take(n)], axis=1)  # ticks k .. k + n
        L.session_block(
            self.k, self.k + n, r.refs, noise, r.bt, r.pr, r.fn_tuple, r.gp, r.lg, self._pool
        )
        self._noise = np.ascontiguousarray(noise[:, -1:])
        self.k += n

    #: ticks of noise drawn ahead at once: each vehicle's generators are called
    #: once per chunk, not once per step (the numbers do not depend on it)
    AHEAD = 64

    def _take(self, n: int) -> np.ndarray:
        """The draws of the next ``n`` ticks, (N, n, n_kinds, 3)."""
        if self._ahead.shape[1] < n:
            more = self._r.draw(max(self.AHEAD, n - self._ahead.shape[1]))
            self._ahead = np.concatenate([self._ahead, more], axis=1)
        out = np.ascontiguousarray(self._ahead[:, :n])
        self._ahead = self._ahead[:, n:]
        return out

    def restart(self, idx, H0=None, T0=None) -> None:
        """Start vehicles ``idx`` again at pose H0 (len(idx) or 1, 4, 4) and twist
        T0, their tick count at 0, their controller state, statistics and wall
        as at the start (the set-point and parameters stay as set)."""
        self._check_open()
        idx = self._indices(idx)
        if idx.size == 0:
            return
        r, bt = self._r, self._r.bt
        bt.H[idx], bt.P[idx] = _initial_state(H0, T0, r.I6[idx])
        for a in (bt.wr, bt.acc, bt.held, bt.contact, bt.status, bt.Tt, bt.W, bt.ext, bt.Y,
                  bt.Yr, bt.sat_time, bt.buf):  # fmt: skip
            a[idx] = 0
        bt.inp[idx] = np.zeros((), dtype=bt.inp.dtype)
        bt.S[idx] = self._S0[idx]
        bt.S[idx, L.S.k0] = self.k
        if r.gust.active:  # a fresh gust, from the vehicle's own restart stream
            bt.S[idx, L.STATE.slice("gust")] = r.gust.stationary([r.restart_rngs[i] for i in idx])
        bt.ST[idx] = self._ST0[idx]
        bt.x[idx] = self._x0[idx]
        bt.xn[idx] = self._x0[idx]
        r.pr.env[idx] = r.env0[idx]
        self._restarted = True
        self._begin(idx)

    def _indices(self, idx):
        if idx is None:
            return self._all
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        if idx.size and (idx.min() < 0 or idx.max() >= self.N):
            raise ValueError(f"vehicle indices must be in 0 .. {self.N - 1}; got {idx.tolist()}")
        return idx

    def set_reference(self, H, idx=None, *, check: bool = True) -> None:
        """The set-point H^I_D of vehicles ``idx`` (default all): (4, 4) or one
        per vehicle; in force from the next law on.  ``check=False`` skips the
        test that each is a pose (for a caller that builds them as poses)."""
        self._check_open()
        r = self._r
        idx = self._indices(idx)
        H = np.asarray(H, dtype=np.float64)
        if H.shape not in ((4, 4), (idx.size, 4, 4)):
            raise ValueError(
                f"reference must be one pose (4, 4) or one per vehicle given ({idx.size}, 4, 4); "
                f"got shape {H.shape}"
            )
        if check:
            H = se3.check_pose(H, "reference")
        if H.shape == (self.N, 4, 4) and idx is self._all:
            full = np.ascontiguousarray(H)
        else:
            full = np.array(r.refs.H[0], order="C")
            full[idx] = np.broadcast_to(H, (idx.size, 4, 4))
        L.session_move_reference(idx, full, r.refs, r.bt, r.pr, r.fn_tuple, r.gp)

    def set_params(self, p, idx=None) -> None:
        """The controller parameters ``p`` (P,) or (len(idx), P) of vehicles
        ``idx`` (default all), in force from the next law on."""
        self._check_open()
        r = self._r
        idx = self._indices(idx)
        P = r.pr.p.shape[1]
        p = np.asarray(p, dtype=np.float64)
        if p.shape not in ((P,), (idx.size, P)):
            raise ValueError(
                f"controller parameters must have shape ({P},) or ({idx.size}, {P}); "
                f"got shape {p.shape}"
            )
        if not np.all(np.isfinite(p)):
            raise ValueError("controller parameters must be finite; got NaN or inf")
        if p.shape == (self.N, P) and idx is self._all:
            full = np.ascontiguousarray(p)
        else:
            full = np.array(r.pr.p, order="C")
            full[idx] = np.broadcast_to(p, (idx.size, P))
        L.session_set_params(idx, full, r.bt, r.pr, r.fn_tuple, r.gp)

    # ------------------------------------------------------------ reading
    @property
    def batch(self) -> L.Batch:
        """The compiled loop's arrays (:class:`phuav.sim.loop.Batch`, N leading),
        live: for a caller that reads many vehicles at once (read, do not write)."""
        return self._r.bt

    @property
    def t(self) -> float:
        """The session's time (s): ticks stepped times the controller period."""
        return self.k * self.dt

    @property
    def ticks(self) -> np.ndarray:
        """(N,) each vehicle's own tick count since its (re)start."""
        return self.k - self._r.bt.S[:, L.S.k0].astype(np.int64)

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """What the controller sees at this tick: pose (N, 4, 4) and body twist (N, 6)."""
        inp = self._r.bt.inp[:, 0]
        return inp["H"].copy(), inp["T"].copy()

    @property
    def sensed_wrench(self) -> np.ndarray:
        """(N, 6) the sensed wrench on the vehicle (τ, f), Ψ_B at the CoM, as the
        controller gets it: the wall's force sensor, or the wrench observer's
        estimate with ``WrenchObserver(as_sensed=True)`` (zeros without either)."""
        return self._r.bt.inp[:, 0]["W_s"].copy()

    @property
    def H(self) -> np.ndarray:
        """(N, 4, 4) the true pose H^I_B."""
        return self._r.bt.H.copy()

    @property
    def twist(self) -> np.ndarray:
        """(N, 6) the true body twist (ω, v)."""
        return self._r.bt.Tt.copy()

    @property
    def rotor_speeds(self) -> np.ndarray:
        """(N, n) the rotors' speeds (rad/s)."""
        return self._r.bt.wr.copy()

    @property
    def wrench(self) -> np.ndarray:
        """(N, 6) the desired wrench of the last law (τ, f)."""
        return self._r.bt.W.copy()

    @property
    def rotor_wrench(self) -> np.ndarray:
        """(N, 6) the rotors' wrench M λ of the last tick."""
        return self._r.bt.Y[:, L.TICK.slice("W_act")].copy()

    @property
    def saturated(self) -> np.ndarray:
        """(N, n) bool, the rotors the last allocation clipped (either limit)."""
        Yr = self._r.bt.Yr
        return (Yr[:, L.YR.sat_lo] > 0.5) | (Yr[:, L.YR.sat_hi] > 0.5)

    @property
    def contact_force(self) -> np.ndarray:
        """(N,) the wall's true normal force (N), 0 out of contact."""
        from phuav.model.environment import CI

        return self._r.bt.contact[:, CI.F_n].copy()

    @property
    def reference(self) -> np.ndarray:
        """(N, 4, 4) the set-points in force."""
        return self._r.refs.H[0].copy()

    @property
    def params(self) -> np.ndarray:
        """(N, P) the controller parameters in force (a copy)."""
        return self._r.pr.p.copy()

    @property
    def diverged(self) -> np.ndarray:
        """(N,) bool, vehicles whose state diverged (status not ok), as soon as the
        physics finds it; the loop stops stepping them (:attr:`stopped`) at their
        next tick, and they stay so until restarted."""
        r = self._r
        return (r.bt.status != K.ST_OK) | (r.bt.S[:, L.S.stop] >= 0)

    @property
    def stopped(self) -> np.ndarray:
        """(N,) bool, vehicles the loop no longer steps: their state diverged, found
        at the tick after the physics failed (:attr:`diverged` says it at once)."""
        return self._r.bt.S[:, L.S.stop] >= 0

    @property
    def status(self) -> np.ndarray:
        """(N,) the kernel's status codes (0: ok)."""
        return self._r.bt.status.copy()

    # ------------------------------------------------------------ ending
    def result(self) -> Result:
        """End the session at this tick: the :class:`Result` of the run so far
        (as ``Simulator.run(t, record="summary")``; its settling time counts from
        the start, whatever set-points were moved since).  Not for a session whose
        vehicles were restarted, which is no single run."""
        self._check_open()
        if self._restarted:
            raise ValueError(
                "this session restarted vehicles, so it is not one run: a Result covers a "
                "run from its start; use Simulator.run for one"
            )
        if self.k < 1:
            raise ValueError("a session's result needs at least one step; call step() first")
        r = self._r
        r.gp[L.G.nticks] = self.k  # this tick is every vehicle's last: logged, no physics
        noise = np.concatenate([self._noise, np.zeros_like(self._noise)], axis=1)
        L.session_block(
            self.k, self.k + 1, r.refs, noise, r.bt, r.pr, r.fn_tuple, r.gp, r.lg, self._pool
        )
        r.times = np.arange(self.k + 1) * self.dt
        out = self.sim._finish(r, self.t)
        self.close()
        return out

    def close(self) -> None:
        """Let go of the threads and the compiled drivers' hold on the arrays."""
        if self._closed:
            return
        self._closed = True
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        L.release()

    def _check_open(self):
        if self._closed:
            raise ValueError("this session is closed (result() or close() ended it)")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        pool = getattr(self, "_pool", None)
        if pool is not None:
            pool.shutdown(wait=False)


def _initial_state(H0, T0, I6) -> tuple[np.ndarray, np.ndarray]:
    """The poses (m, 4, 4) and momenta P = I T (m, 6) of m vehicles (I6 (m, 6, 6))
    from H0 and the body twists T0, each one for all or one per vehicle; checked."""
    m = I6.shape[0]
    H = se3.check_pose(np.eye(4) if H0 is None else H0, "H0")
    if H.shape not in ((4, 4), (1, 4, 4), (m, 4, 4)):
        raise ValueError(
            f"H0 must be one pose (4, 4) or one per vehicle ({m}, 4, 4); got shape {H.shape}"
        )
    T = np.zeros(6) if T0 is None else np.asarray(T0, dtype=np.float64)
    if T.shape not in ((6,), (1, 6), (m, 6)):
        raise ValueError(
            f"T0 must be one body twist (6,) or one per vehicle ({m}, 6); got shape {T.shape}"
        )
    if not np.all(np.isfinite(T)):
        raise ValueError("T0 must be finite; got NaN or inf in the initial twist (ω, v)")
    # order="C": a copy of a broadcast view would otherwise put the vehicle index
    # innermost, which compiles a second, slower kernel layout
    H = np.array(np.broadcast_to(H, (m, 4, 4)), order="C")
    T = np.broadcast_to(T, (m, 6))
    return H, np.ascontiguousarray(np.einsum("nij,nj->ni", I6, T))


def _meta_row(spec: ControllerSpec) -> np.ndarray:
    """A controller's CTRL_META row."""
    row = np.zeros(L.CTRL_META.size)
    row[L.CM.m_hat] = spec.gravity_mass
    row[L.CTRL_META.slice("H_B_CS")] = spec.H_B_CS.ravel()
    return row


def _check_log_fits(nbytes: int, N: int, n_ticks: int, log_every: int) -> None:
    """Refuse a full log larger than the machine's memory, naming the fix."""
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):  # not a POSIX system: let numpy decide
        return
    if nbytes > 0.5 * total:
        raise MemoryError(
            f"record='full' would log {N} vehicles x {n_ticks // log_every + 1} ticks "
            f"({nbytes / 2**30:.1f} GiB, more than half of this machine's "
            f"{total / 2**30:.1f} GiB); use record='summary' (headline numbers only) or a "
            f"larger log_every (now {log_every})"
        )


def _series(lg, S, times, log_every, summary_only) -> dict:
    """The logged rows as time-major series (K, N, ...), views into the log buffers;
    vehicles that stopped early keep their last logged row.  The last row is at the
    time the last vehicle stopped."""
    n_rows = int(S[:, L.S.log_k].max()) + 1
    lgr, lr, lx = lg.LG[:n_rows], lg.LR[:n_rows], lg.LX[:n_rows]
    for i in np.flatnonzero(S[:, L.S.log_k] < n_rows - 1):
        j = int(S[i, L.S.log_k])
        lgr[j + 1 :, i] = lgr[j, i]
        lr[j + 1 :, i] = lr[j, i]
        lx[j + 1 :, i] = lx[j, i]
    k_end = int(S[:, L.S.stop].max())
    if summary_only:
        t = np.array([0.0, times[k_end]])[:n_rows]
    else:
        t = times[np.minimum(np.arange(n_rows) * log_every, k_end)]
    Kn = lgr.shape[:2]
    shapes = {"H": (4, 4), "HID": (4, 4), "E_ref": (), "f_meas": (), "H_p": ()}
    out = {"t": t}
    for f in L.LOG.fields:  # views: the last axis is contiguous
        out[f.name] = lgr[..., L.LOG.slice(f.name)].reshape(Kn + shapes.get(f.name, (f.size,)))
    out["lam"] = lr[:, :, L.YR.lam]
    out["lam_cmd"] = lr[:, :, L.YR.lam_cmd]
    out["w_cmd"] = lr[:, :, L.YR.w_cmd]
    out["sat_lo"] = lr[:, :, L.YR.sat_lo] > 0.5
    out["sat_hi"] = lr[:, :, L.YR.sat_hi] > 0.5
    out["x_ctrl"] = lx
    return out


def simulate_closed_loop(*args, duration: float, H0=None, T0=None, **kwargs) -> Result:
    """Shorthand: ``Simulator(*args, **kwargs).run(duration, H0=H0, T0=T0)``."""
    return Simulator(*args, **kwargs).run(duration, H0=H0, T0=T0)
