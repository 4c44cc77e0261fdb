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

With ``ideal=True`` the EB-PBC law is evaluated inside the kernel at every
integrator stage on the true state: no hold, no motor lag, no limits.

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

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from . import _kernel as K
from . import se3
from .controller import C_M, C_SIZE, EBPBC, _g_wrench
from .controller import _g_potential as _g_Hp
from .environment import Environment, GustState, SensorState
from .reference import Schedule
from .results import Result, RunStats, derive_energies, energy_constants
from .sensing import Estimator, Sensing, Timing
from .vehicle import Multirotor, allocate, per_vehicle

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
        """Set-points at every tick, (K, 4, 4) or (K, N, 4, 4), when cheaply known."""
        r = self.reference
        if isinstance(r, Schedule):
            return r.poses(times)
        if not callable(r):
            R = se3.check_pose(np.asarray(r, dtype=np.float64), "reference")
            return np.broadcast_to(R, (len(times),) + R.shape)
        return None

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
        if int(log_every) < 1:
            raise ValueError(f"log_every must be a whole number >= 1; got {log_every}")
        N = self.N
        tm = self.timing
        dt_c = tm.control_dt
        n_ticks = int(round(duration / dt_c))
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
        I6inv = np.linalg.inv(I6)
        P = np.einsum("nij,nj->ni", I6, T0)
        am = self.vehicles if self.allocation_model is None else [self.allocation_model] * N
        M_true = per_vehicle(self.vehicles, lambda v: v.allocation_matrix)
        M = per_vehicle(am, lambda v: v.allocation_matrix)
        Mp = per_vehicle(am, lambda v: v.allocation_pinv)
        lo = per_vehicle(am, lambda v: v.thrust_min)
        hi = per_vehicle(am, lambda v: v.thrust_max)
        kf = rot[:, :, K.R_KF]
        om_idle = per_vehicle(self.vehicles, lambda v: v.omega_idle)
        om_max = per_vehicle(self.vehicles, lambda v: v.omega_max)
        pwm = self.vehicles[0].pwm
        has_ctrl = self._pbc is not None
        ctrl = per_vehicle(self._pbc, lambda c: c.params) if has_ctrl else np.zeros((N, C_SIZE))
        m_hat = ctrl[:, C_M] if has_ctrl else None
        env = np.broadcast_to(self.environment.params(), (N, K.E_SIZE)).copy()
        rng = np.random.default_rng(self.seed)
        rng_wind, rng_sense, rng_force = rng.spawn(3)
        gust = GustState(self.environment.wind, N, dt_c, rng_wind)
        wall = self.environment.wall
        fsensor = SensorState(wall, N, dt_c, rng_force)
        r_E = per_vehicle(self.vehicles, lambda v: v.H_B_E[:3, 3])
        est = Estimator(self.sensing, dt_c, rng_sense)
        ext = self.environment.external
        acc = np.zeros((N, K.ACC_SIZE))
        held = np.zeros((N, K.HELD_SIZE))
        status = np.zeros(N, dtype=np.int64)
        contact = np.zeros((N, 7))
        wr = np.zeros((N, rot.shape[1]))
        parallel = self.parallel if self.parallel is not None else N >= 64
        advance = K.advance_parallel if parallel else K.advance_serial
        E_ref = np.zeros(N)
        HID_prev = None
        times = np.arange(n_ticks + 1) * dt_c
        refs = self._references(times)
        if refs is not None:
            moved = np.zeros(n_ticks + 1, dtype=bool)
            moved[1:] = np.any(refs[1:] != refs[:-1], axis=tuple(range(1, refs.ndim)))
        summary_only = record == "summary"
        log = _Log(2 if summary_only else n_ticks // log_every + 2)
        consts = energy_constants(self.vehicles, self._pbc, wall, m_hat, g)
        stats = RunStats(N, rot.shape[1]) if summary_only else None
        balance0 = None
        fail_t = np.full(N, np.nan)
        t = 0.0

        def step(nsub):
            advance(
                H,
                P,
                wr,
                acc,
                veh,
                rot,
                ctrl,
                HID,
                env,
                held,
                w_cmd,
                tm.physics_dt,
                nsub,
                self.ideal,
                has_ctrl,
                status,
                contact,
            )

        for k in range(n_ticks + 1):
            t = times[k]
            T = np.einsum("nij,nj->ni", I6inv, P)
            if refs is not None:
                changed = bool(moved[k])
                if HID_prev is None or changed:  # else the held set-point object is reused
                    HID = np.array(np.broadcast_to(refs[k], (N, 4, 4)), order="C")
            else:
                HID = np.array(self._reference(t), order="C")
                changed = HID_prev is not None and not np.array_equal(HID, HID_prev)
            if changed and has_ctrl:
                E_ref += _g_Hp(ctrl, H, HID) - _g_Hp(ctrl, H, HID_prev)
            HID_prev = HID
            if self.ideal:
                W_des = _g_wrench(ctrl, H, T, HID)
            else:
                Hm, Tm = est.measure(H, T)
                if has_ctrl:
                    W_des = _g_wrench(ctrl, Hm, Tm, HID)
                else:
                    W_des = np.asarray(self.controller.wrench(Hm, Tm, HID), dtype=np.float64)
                    if W_des.shape != (N, 6):
                        W_des = np.broadcast_to(W_des, (N, 6))
            if self.ideal:
                lam_u = np.einsum("nij,nj->ni", Mp, W_des)
                lam_cmd = lam_u
                dW = np.zeros((N, 6))
                sat_lo = lam_u < lo
                sat_hi = lam_u > hi
            else:
                a = allocate(M, Mp, lo, hi, W_des)
                lam_cmd, dW, sat_lo, sat_hi = (
                    a.thrust,
                    a.delta_wrench,
                    a.saturated_low,
                    a.saturated_high,
                )
            w_cmd = np.sqrt(np.maximum(lam_cmd, 0.0) / kf)
            if k == 0:
                wr[:] = w_cmd  # motors start at their first command (spun up, armed)
                step(0)
            lam_act = lam_u if self.ideal else kf * wr * wr
            pwm_cmd = pwm.percent(w_cmd, om_idle, om_max)
            held[:, :3] = gust.velocity()
            if ext is not None:
                held[:, 3:9] = np.broadcast_to(ext.wrench(t, H, T), (N, 6))
            held[:, 9:15] = dW
            p_tip = H[:, :3, 3] + np.einsum("nij,nj->ni", H[:, :3, :3], r_E)
            ft_meas, f_meas = fsensor.read(contact[:, 4:7], p_tip)
            last = k == n_ticks or not np.any(status == K.ST_OK)
            if summary_only:
                blk = {"H": H[None], "P": P[None], "acc": acc[None], "E_ref": E_ref[None]}
                pot = _g_Hp(ctrl, H, HID)[None] if has_ctrl else None
                if balance0 is None:  # the raw balances at t = 0 are the reference
                    raw = derive_energies(blk, consts, pot, {"balance": 0.0, "balance_phys": 0.0})
                    balance0 = {key: raw[key] for key in ("balance", "balance_phys") if key in raw}
                d = derive_energies(blk, consts, pot, balance0)
                ok_now = (status == K.ST_OK)[None]
                stats.update(
                    t,
                    d.get("H_CS", blk["H"]),
                    HID[None],
                    contact[None, :, 0],
                    (sat_lo | sat_hi)[None] & ok_now[..., None],
                    0.0 if last else dt_c,
                    d.get("balance"),
                    d.get("H_cl"),
                )
                stats.dt = dt_c
            if (k == 0 or last) if summary_only else (k % log_every == 0 or k == n_ticks):
                log.append(
                    t=t,
                    H=H,
                    T=T,
                    HID=HID,
                    P=P,
                    lam=lam_act,
                    lam_cmd=lam_cmd,
                    pwm=pwm_cmd,
                    W_des=W_des,
                    dW=dW,
                    W_act=np.einsum("nij,nj->ni", M_true, lam_act),
                    acc=acc,
                    E_ref=E_ref,
                    contact=contact,
                    f_meas=f_meas,
                    ft_meas=ft_meas,
                    sat_lo=sat_lo,
                    sat_hi=sat_hi,
                )
            if k == n_ticks or not np.any(status == K.ST_OK):
                break
            st_before = status.copy()
            step(tm.substeps)
            newly = (status != K.ST_OK) & (st_before == K.ST_OK)
            fail_t[newly] = t + dt_c
            gust.advance()
            if progress is not None:
                progress(t + dt_c)
        series = log.finish()
        pot = None
        if has_ctrl:
            pot = _g_Hp(ctrl[None], series["H"], series["HID"])
        return Result.from_series(
            series,
            stats=stats,
            balance0=balance0,
            status=status,
            fail_time=fail_t,
            vehicles=self.vehicles,
            controllers=self._pbc,
            wall=wall,
            potential=pot,
            m_hat=m_hat,
            g=g,
            meta={
                "ideal": self.ideal,
                "timing": {"physics_dt": tm.physics_dt, "control_rate": tm.control_rate},
                "seed": self.seed,
                "N": N,
                "duration": duration,
            },
        )


class _Log:
    """Preallocated time-major log: each field is (K, N, ...)."""

    def __init__(self, capacity: int):
        self.cap = capacity
        self.k = 0
        self.data: dict[str, np.ndarray] = {}
        self.t = np.empty(capacity)

    def append(self, t, **arrays):
        k = self.k
        for name, v in arrays.items():
            a = self.data.get(name)
            if a is None:
                v = np.asarray(v)
                a = self.data[name] = np.empty((self.cap,) + v.shape, dtype=v.dtype)
            a[k] = v
        self.t[k] = t
        self.k += 1

    def finish(self) -> dict:
        out = {name: a[: self.k] for name, a in self.data.items()}
        out["t"] = self.t[: self.k].copy()
        return out


def simulate_closed_loop(*args, duration: float, H0=None, T0=None, **kwargs) -> Result:
    """Shorthand: ``Simulator(*args, **kwargs).run(duration, H0=H0, T0=T0)``."""
    return Simulator(*args, **kwargs).run(duration, H0=H0, T0=T0)
