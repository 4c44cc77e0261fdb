"""The closed-loop simulator: vehicle, controller, environment, sensing, timing.

A run alternates, at the controller rate (default 100 Hz, zero-order hold):

1. the estimator turns the true state into what the controller sees
   (:mod:`phuav.sensing`);
2. the controller returns the desired body wrench W_des (any object with
   ``wrench(H_IB, T_B, H_ID) -> (N, 6)``, the controller protocol);
3. the allocation clips ``λ = M⁺ W_des`` to the thrust limits and reports
   ΔW_c (Remark 3); rotor speed commands ``√(λ/k_f)`` are held;
4. the compiled kernel advances the physics by whole RKMK4 steps (default
   1 ms) with motor lag, the wall and the wind at every stage.

All of a tick but the controller is compiled (:mod:`phuav._loop`).  With the
built-in :class:`EBPBC`, a set-point known in advance (a pose or a
:class:`~phuav.reference.Schedule`) and no Python environment, the whole loop
runs compiled, a block of ticks per call, vehicles in parallel; any other
controller (or a reference given as a function of time, or an
``Environment(external=...)``) is called from Python at every tick between
the same compiled halves of the tick, so both give the same numbers.

With ``ideal=True`` the EB-PBC law is evaluated inside the kernel at every
integrator stage on the true state: no hold, no motor lag, no limits.

The vehicles of a batch are independent: one whose state diverges stops at
the tick that finds it (its statistics and log end there, later log rows
repeat its last one), and the run ends when every vehicle has stopped.

Energy bookkeeping (J), checked by the tests: for an EB-PBC controller ::

    H_cl + V_wall + E_damp + E_contact − E_wind − E_mismatch − E_ext − E_ref = const

with ``H_cl = ½ Pᵀ I⁻¹ P + H_p + (m − m̂) g z`` (the last term is zero unless
the controller's mass m̂ differs from the vehicle's), ``E_ref`` the energy
injected by moving the set-point (H_p jumps at the ticks where Ψ_D moves), and
the others the kernel's integrals (:mod:`phuav._kernel`); ``E_mismatch``
holds all of ∫ Tᵀ (W_act − W_cl) dt, and its part due to the allocation's
clipping alone, ∫ Tᵀ ΔW_c dt, is reported as ``E_saturation``.  For any controller
the physical balance ``H − E_act − E_wind − E_ext + E_wall_work = const``
holds too.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from phuav.control.ebpbc import C_M, C_SIZE, EBPBC, _g_wrench
from phuav.lie import se3
from phuav.model.environment import Environment, GustState, SensorState
from phuav.model.reference import Schedule
from phuav.model.sensing import Estimator, Sensing, Timing
from phuav.model.vehicle import Multirotor, allocation_rows, per_vehicle
from phuav.sim import kernel as K
from phuav.sim import loop as L
from phuav.sim.results import Result, RunStats, energy_constants

__all__ = ["Simulator", "simulate_closed_loop"]

Reference = Callable[[float], np.ndarray]


def _stack_vehicles(vehicles: Sequence[Multirotor]):
    n = {v.n_rotors for v in {id(v): v for v in vehicles}.values()}
    if len(n) != 1:
        raise ValueError(
            f"all vehicles of a batch must have the same number of rotors; got {sorted(n)}"
        )
    nr = n.pop()

    def veh_row(v):
        row = np.zeros(K.V_SIZE)
        row[K.V_M] = v.mass
        row[K.V_JINV : K.V_JINV + 9] = np.linalg.inv(v.J).ravel()
        r_E = v.H_B_E[:3, 3]
        row[K.V_RE : K.V_RE + 3] = r_E
        # effective mass of the tip for tangential pushes: 1/m + |r_E|²/J_min
        row[K.V_MEFF] = 1.0 / (1.0 / v.mass + r_E @ r_E / np.linalg.eigvalsh(v.J)[0])
        return row

    def rot_rows(v):
        r = np.zeros((nr, K.R_SIZE))
        r[:, K.R_COL : K.R_COL + 6] = v.allocation_matrix.T
        r[:, K.R_KF] = v.k_f
        r[:, K.R_TAU] = v.tau_m
        return r

    return per_vehicle(vehicles, veh_row), per_vehicle(vehicles, rot_rows)


@dataclass
class Simulator:
    """Closed-loop simulation of one or N vehicles stepped in one call.

    Parameters
    ----------
    vehicle : a :class:`Multirotor`, or a sequence of them (a batch; same rotor count).
    controller : :class:`EBPBC`, a sequence of them (one per vehicle), or any
        object with ``wrench(H_IB, T_B, H_ID) -> (N, 6)``.
    reference : the desired pose H^I_D, a (4, 4) array or a function of time
        returning (4, 4) or (N, 4, 4).
    environment : wall, wind and user wrench (:class:`Environment`).
    timing, sensing : see :mod:`phuav.sensing`.
    ideal : evaluate the EB-PBC law continuously with perfect actuation.
    n : batch size when a single vehicle and controller are given.
    allocation_model : the vehicle the flight stack believes it flies (its M
        and thrust limits are used by the allocation), default the vehicle
        itself; a nominal model here and a perturbed ``vehicle`` simulate
        model uncertainty (Remark 3).
    gravity : m/s², default the EB-PBC controller's g, else 9.81.
    seed : seeds every random stream (gusts, sensor noise).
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
    seed: int = 0
    parallel: bool | None = None

    def __post_init__(self):
        vs = [self.vehicle] if isinstance(self.vehicle, Multirotor) else list(self.vehicle)
        cs = self.controller if isinstance(self.controller, (list, tuple)) else None
        N = max(len(vs), len(cs) if cs else 1, self.n or 1)
        if len(vs) == 1:
            vs = vs * N
        if len(vs) != N:
            raise ValueError(f"got {len(vs)} vehicles for a batch of {N}")
        self.vehicles = vs
        self.N = N
        if cs is not None:
            if len(cs) == 1:
                cs = list(cs) * N
            if len(cs) != N or not all(isinstance(c, EBPBC) for c in cs):
                raise ValueError("a controller list must hold one EBPBC per vehicle")
            self._pbc = list(cs)
        elif isinstance(self.controller, EBPBC):
            self._pbc = [self.controller] * N
        else:
            if not callable(getattr(self.controller, "wrench", None)):
                raise TypeError(
                    "controller must be an EBPBC or have a method wrench(H_IB, T_B, H_ID) -> (N, 6)"
                )
            self._pbc = None
        if self.ideal and self._pbc is None:
            raise ValueError(
                "ideal=True evaluates the EB-PBC law inside the compiled integrator; it needs an "
                "EBPBC controller (other controllers run with the zero-order hold)"
            )
        if not isinstance(self.environment, Environment):
            raise TypeError("environment must be a phuav.Environment")

    # ---------------------------------------------------------- helpers
    def _reference(self, t: float) -> np.ndarray:
        r = self.reference(t) if callable(self.reference) else self.reference
        r = np.asarray(r, dtype=np.float64)
        return np.broadcast_to(r, (self.N, 4, 4))

    def _references(self, times: np.ndarray):
        """Set-points known before the run, (K+1, 1, 4, 4) (one per tick) or
        (1, 1 or N, 4, 4) (constant); None for a function of time."""
        r = self.reference
        if isinstance(r, Schedule):
            return np.ascontiguousarray(np.asarray(r.poses(times), dtype=np.float64)[:, None])
        if callable(r):
            return None
        R = se3.check_pose(np.asarray(r, dtype=np.float64), "reference")
        if R.ndim == 3 and R.shape[0] == 1:
            R = R[0]
        if R.ndim == 2:
            return np.ascontiguousarray(R[None, None])
        if R.shape != (self.N, 4, 4):
            raise ValueError(
                f"reference must be one pose (4, 4) or one per vehicle ({self.N}, 4, 4); "
                f"got shape {R.shape}"
            )
        return np.ascontiguousarray(R[None])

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
        headline numbers (:class:`~phuav.results.RunStats`, energy balance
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
        N = self.N
        tm = self.timing
        dt_c = tm.control_dt
        n_ticks = int(round(duration / dt_c))
        log_every = int(log_every)
        # order="C": a copy of a broadcast view would otherwise put the vehicle index
        # innermost, which compiles a second, slower kernel layout
        H = np.array(
            np.broadcast_to(se3.check_pose(np.eye(4) if H0 is None else H0, "H0"), (N, 4, 4)),
            order="C",
        )
        T0 = np.zeros(6) if T0 is None else np.asarray(T0, dtype=np.float64)
        if T0.shape[-1:] != (6,) or not np.all(np.isfinite(T0)):
            raise ValueError(f"T0 must be finite with shape (..., 6); got shape {T0.shape}")
        T0 = np.array(np.broadcast_to(T0, (N, 6)), order="C")
        veh, rot = _stack_vehicles(self.vehicles)
        if self.gravity is not None:
            g = float(self.gravity)
        else:
            g = self._pbc[0].g if self._pbc else 9.81
        veh[:, K.V_G] = g
        I6 = per_vehicle(self.vehicles, lambda v: v.inertia)
        P = np.ascontiguousarray(np.einsum("nij,nj->ni", I6, T0))
        am = self.vehicles if self.allocation_model is None else [self.allocation_model] * N
        alm = allocation_rows(
            per_vehicle(am, lambda v: v.allocation_matrix),
            per_vehicle(am, lambda v: v.allocation_pinv),
            per_vehicle(am, lambda v: v.thrust_min),
            per_vehicle(am, lambda v: v.thrust_max),
        )
        nr = rot.shape[1]
        has_ctrl = self._pbc is not None
        ctrl = per_vehicle(self._pbc, lambda c: c.params) if has_ctrl else np.zeros((N, C_SIZE))
        m_hat = ctrl[:, C_M] if has_ctrl else None
        env = np.broadcast_to(self.environment.params(), (N, K.E_SIZE)).copy()
        rng = np.random.default_rng(self.seed)
        rng_wind, rng_sense, rng_force = rng.spawn(3)
        gust = GustState(self.environment.wind, N, dt_c, rng_wind)
        fsensor = SensorState(self.environment.wall, N, dt_c, rng_force)
        est = Estimator(self.sensing, dt_c, rng_sense)
        ext = self.environment.external
        summary_only = record == "summary"

        # the loop's settings (see phuav._loop)
        gp = np.zeros(L.G_SIZE)
        gp[L.G_DT_C] = dt_c
        gp[L.G_H] = tm.physics_dt
        gp[L.G_NSUB] = tm.substeps
        gp[L.G_NTICKS] = n_ticks
        gp[L.G_LOGEVERY] = log_every
        gp[L.G_SUMMARY] = summary_only
        gp[L.G_IDEAL] = self.ideal
        gp[L.G_HASCTRL] = has_ctrl
        gp[L.G_DELAY] = est.delay
        gp[L.G_SIG : L.G_SIG + 4] = est.sig
        streams = [] if self.ideal else [est]  # the ideal loop measures nothing
        gp[L.G_NZE : L.G_NZE + 4] = -1.0 if self.ideal else est.slots
        ke = 0 if self.ideal else est.n_kinds
        gp[L.G_WMEAN : L.G_WMEAN + 3] = gust.mean
        gp[L.G_GA] = gust.a
        gp[L.G_GB] = gust.b
        gp[L.G_NZG] = ke if gust.active else -1.0
        streams.append(gust)
        gp[L.G_SBIAS : L.G_SBIAS + 6] = fsensor.bias
        gp[L.G_SSIG : L.G_SSIG + 2] = fsensor.sig
        sl = fsensor.slots
        gp[L.G_NZS : L.G_NZS + 2] = np.where(sl >= 0, sl + ke + gust.n_kinds, -1.0)
        gp[L.G_SALPHA] = fsensor.alpha
        streams.append(fsensor)
        n_kinds = sum(st.n_kinds for st in streams)

        # state
        acc = np.zeros((N, K.ACC_SIZE))
        held = np.zeros((N, K.HELD_SIZE))
        status = np.zeros(N, dtype=np.int64)
        contact = np.zeros((N, 7))
        wr = np.zeros((N, nr))
        HIDc = np.zeros((N, 4, 4))
        Tt = np.zeros((N, 6))
        Hm = np.zeros((N, 4, 4))
        Tm = np.zeros((N, 6))
        W = np.zeros((N, 6))
        Ext = np.zeros((N, 6))
        Y = np.zeros((N, L.Y_SIZE))
        Yr = np.zeros((N, L.YR_SIZE, nr))
        S = np.zeros((N, L.S_SIZE))
        S[:, L.S_FAIL] = np.nan
        S[:, L.S_STOP] = -1.0
        S[:, L.S_LOGK] = -1.0
        S[:, L.S_GU : L.S_GU + 3] = gust.u
        stats = RunStats(N, nr, dt_c)
        buf = np.zeros((N, est.delay + 1, 22))
        n_log = 2 if summary_only else n_ticks // log_every + 2
        _check_log_fits(n_log * N * (L.L_SIZE + L.LR_SIZE * nr) * 8, N, n_ticks, log_every)
        LG = np.zeros((n_log, N, L.L_SIZE))
        LR = np.zeros((n_log, N, L.LR_SIZE, nr))

        times = np.arange(n_ticks + 1) * dt_c
        refs = self._references(times)
        fused = has_ctrl and ext is None and refs is not None
        if fused:
            par = self.parallel if self.parallel is not None else N >= 2
            run_block = L.run_block_parallel if par else L.run_block_serial
        else:
            par = self.parallel if self.parallel is not None else N >= 64
            begin = L.begin_parallel if par else L.begin_serial
            end = L.end_parallel if par else L.end_serial
        # ticks per call: bounded by the noise drawn ahead (~32 MB) and by the work
        # between progress reports (~2e7 vehicle-steps)
        per_tick = max(1, n_kinds * 3 * N)
        block = min(
            n_ticks + 1, max(1, 4_000_000 // per_tick), max(1, 20_000_000 // (N * tm.substeps))
        )
        k0 = 0
        while k0 <= n_ticks:
            k1 = min(n_ticks + 1, k0 + block)
            # each stream draws, tick by tick, (N, 3) per noise kind that is on
            parts = [
                st.rng.standard_normal((k1 - k0, st.n_kinds, N, 3)) for st in streams if st.n_kinds
            ]
            noise = np.concatenate(parts, axis=1) if parts else np.zeros((k1 - k0, 0, N, 3))
            if fused:
                run_block(
                    k0, k1, refs, noise, H, P, wr, acc, held, contact, status, HIDc, Tt, Hm, Tm,
                    W, Ext, Y, Yr, S, stats.rows, stats.sat_time, buf, LG, LR, veh, rot, alm,
                    ctrl, env, gp,
                )  # fmt: skip
                if progress is not None:
                    progress(min(k1, n_ticks) * dt_c)
            else:
                for k in range(k0, k1):
                    t = times[k]
                    if refs is not None:
                        ref = refs[k if refs.shape[0] > 1 else 0][None]
                    else:
                        ref = np.array(self._reference(t), order="C")[None]
                    begin(k, k - k0, ref, noise, H, P, HIDc, Tt, Hm, Tm, S, buf, veh, ctrl, gp)
                    if has_ctrl:
                        W[:] = (
                            _g_wrench(ctrl, H, Tt, HIDc)
                            if self.ideal
                            else _g_wrench(ctrl, Hm, Tm, HIDc)
                        )
                    else:
                        est_now = (Hm.copy(), Tm.copy(), HIDc.copy())  # the controller's own
                        W[:] = _controller_wrench(self.controller, *est_now, N)
                    if ext is not None:
                        Ext[:] = np.broadcast_to(ext.wrench(t, H.copy(), Tt.copy()), (N, 6))
                    end(
                        k, k - k0, noise, H, P, wr, acc, held, contact, status, HIDc, Tt, W, Ext,
                        Y, Yr, S, stats.rows, stats.sat_time, LG, LR, veh, rot, alm, ctrl, env, gp,
                    )  # fmt: skip
                    if progress is not None and k < n_ticks:
                        progress(t + dt_c)
                    if np.all(S[:, L.S_STOP] >= 0):
                        break
            if np.all(S[:, L.S_STOP] >= 0):
                break
            k0 = k1
        series = _series(LG, LR, S, times, log_every, summary_only, n_ticks)
        series["pwm"] = self.vehicles[0].pwm.percent(
            series.pop("w_cmd"),
            per_vehicle(self.vehicles, lambda v: v.omega_idle),
            per_vehicle(self.vehicles, lambda v: v.omega_max),
        )
        Hp = series.pop("H_p")  # the loop's H_p (33) at each logged tick
        pot = Hp if has_ctrl else None
        return Result.from_series(
            series,
            stats=stats,
            status=status,
            fail_time=S[:, L.S_FAIL].copy(),
            vehicles=self.vehicles,
            consts=energy_constants(veh, env, ctrl, m_hat, has_ctrl),
            potential=pot,
            meta={
                "ideal": self.ideal,
                "timing": {"physics_dt": tm.physics_dt, "control_rate": tm.control_rate},
                "seed": self.seed,
                "N": N,
                "duration": duration,
            },
        )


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


def _controller_wrench(controller, Hm, Tm, HID, N) -> np.ndarray:
    """A protocol controller's desired wrench, as (N, 6) (from (N, 6) or (6,)).

    It gets its own copies of the estimate and set-points: it may keep them."""
    W = np.asarray(controller.wrench(Hm, Tm, HID), dtype=np.float64)
    try:
        return np.broadcast_to(W, (N, 6))
    except ValueError:
        raise ValueError(
            f"controller.wrench(H_IB, T_B, H_ID) must return the body wrench (tau, f) with "
            f"shape (N, 6) = ({N}, 6) or (6,); got shape {W.shape}"
        ) from None


def _series(LG, LR, S, times, log_every, summary_only, n_ticks) -> dict:
    """The logged rows as time-major series (K, N, ...), views into the log buffers;
    vehicles that stopped early keep their last logged row.  The last row is at the
    time the last vehicle stopped."""
    n_rows = int(S[:, L.S_LOGK].max()) + 1
    lg = LG[:n_rows]
    lr = LR[:n_rows]
    for i in np.flatnonzero(S[:, L.S_LOGK] < n_rows - 1):
        j = int(S[i, L.S_LOGK])
        lg[j + 1 :, i] = lg[j, i]
        lr[j + 1 :, i] = lr[j, i]
    k_end = int(S[:, L.S_STOP].max())
    if summary_only:
        t = np.array([0.0, times[k_end]])[:n_rows]
    else:
        t = times[np.minimum(np.arange(n_rows) * log_every, k_end)]
    Kn = lg.shape[:2]

    def col(a, b, shape=None):
        shape = (b - a,) if shape is None else shape
        return lg[..., a:b].reshape(Kn + shape)  # a view: the last axis is contiguous

    return {
        "t": t,
        "H": col(L.L_H, L.L_H + 16, (4, 4)),
        "T": col(L.L_T, L.L_T + 6),
        "HID": col(L.L_HID, L.L_HID + 16, (4, 4)),
        "P": col(L.L_P, L.L_P + 6),
        "acc": col(L.L_ACC, L.L_ACC + K.ACC_SIZE),
        "E_ref": col(L.L_EREF, L.L_EREF + 1, ()),
        "contact": col(L.L_CONTACT, L.L_CONTACT + 7),
        "W_des": col(L.L_W, L.L_W + 6),
        "dW": col(L.L_DW, L.L_DW + 6),
        "W_act": col(L.L_WACT, L.L_WACT + 6),
        "ft_meas": col(L.L_FT, L.L_FT + 6),
        "f_meas": col(L.L_FMEAS, L.L_FMEAS + 1, ()),
        "H_p": col(L.L_HP, L.L_HP + 1, ()),
        "lam": lr[:, :, L.YR_LACT],
        "lam_cmd": lr[:, :, L.YR_LCMD],
        "w_cmd": lr[:, :, L.YR_WCMD],
        "sat_lo": lr[:, :, L.YR_SLO] > 0.5,
        "sat_hi": lr[:, :, L.YR_SHI] > 0.5,
    }


def simulate_closed_loop(*args, duration: float, H0=None, T0=None, **kwargs) -> Result:
    """Shorthand: ``Simulator(*args, **kwargs).run(duration, H0=H0, T0=T0)``."""
    return Simulator(*args, **kwargs).run(duration, H0=H0, T0=T0)
