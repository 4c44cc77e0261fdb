"""A run's result: time series, energies, why it ended; tables, files and plots."""

from __future__ import annotations

import enum
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from phuav._jit import JIT, core, local
from phuav.control.ebpbc import C_HCS
from phuav.lie import se3
from phuav.lie.se3 import _so3_log_into
from phuav.model.dynamics import _twist_into
from phuav.model.vehicle import per_vehicle
from phuav.sim import kernel as K

__all__ = ["Result", "RunStats", "Status", "derive_energies", "energy_constants"]


class Status(enum.Enum):
    """Why a run (one vehicle of a batch) ended."""

    FINISHED = "finished"
    DIVERGED_NONFINITE = "diverged: non-finite state (NaN/Inf)"
    DIVERGED_UNBOUNDED = f"diverged: position beyond {K.MAX_POSITION:g} m"


_STATUS = {
    K.ST_OK: Status.FINISHED,
    K.ST_NONFINITE: Status.DIVERGED_NONFINITE,
    K.ST_UNBOUNDED: Status.DIVERGED_UNBOUNDED,
}


@dataclass
class Result:
    """Time series of a simulation, time-major: ``series[name]`` is (K, N, ...).

    Fields of ``series``: ``t`` (K,), ``H`` pose, ``T`` body twist (ω, v),
    ``HID`` set-point, ``lam``/``lam_cmd`` actual/commanded thrusts (N),
    ``pwm`` commanded PWM %, ``W_des`` desired wrench, ``W_act`` achieved
    rotor wrench, ``dW`` ΔW_c (Remark 3), ``acc`` energy integrals (see
    :mod:`phuav._kernel`), ``contact`` (F_n, wall power, dissipation, wind
    power), ``f_meas`` force-sensor reading, ``sat_lo``/``sat_hi`` flags, and
    the derived energies ``E_kin``, ``H_p``, ``H_cl``, ``V_wall``, ``E_ref``,
    ``balance`` (closed-loop energy-balance residual) and ``balance_phys``.
    """

    series: dict
    status: np.ndarray
    fail_time: np.ndarray
    meta: dict = field(default_factory=dict)
    rotor_limits: tuple | None = None
    stats: RunStats | None = None

    # ------------------------------------------------------------ build
    @classmethod
    def from_series(cls, s, *, status, fail_time, vehicles, consts, potential, meta, stats):
        """A Result from the simulator's log ``s`` (derived energies are added)."""
        s.update(derive_energies(s, consts, potential))
        lim = (
            per_vehicle(vehicles, lambda v: v.thrust_min),
            per_vehicle(vehicles, lambda v: v.thrust_max),
        )
        meta = dict(meta)
        meta["vehicle"] = vehicles[0].name
        meta["n_rotors"] = vehicles[0].n_rotors
        return cls(s, status, fail_time, meta, lim, stats)

    # ------------------------------------------------------------ status
    @property
    def t(self) -> np.ndarray:
        return self.series["t"]

    @property
    def n_vehicles(self) -> int:
        return self.series["H"].shape[1]

    def status_of(self, i: int = 0) -> Status:
        return _STATUS[int(self.status[i])]

    @property
    def ok(self) -> bool:
        """True when every vehicle finished without diverging."""
        return bool(np.all(self.status == K.ST_OK))

    def reason(self, i: int = 0) -> str:
        """Why vehicle i's run ended, as a sentence."""
        st = self.status_of(i)
        if st is Status.FINISHED:
            return f"finished at t = {self.t[-1]:.3f} s"
        tf = float(self.fail_time[i])
        later = self.t[-1] > tf + 1e-9
        return f"{st.value} at t = {tf:.3f} s (" + (
            f"logged up to then; the batch ran to t = {self.t[-1]:.3f} s)"
            if later
            else f"log kept up to t = {self.t[-1]:.3f} s)"
        )

    # ------------------------------------------------------------ tables
    def to_pandas(self, vehicle: int = 0):
        """One vehicle's log as a DataFrame (the columns of ``log.csv``)."""
        import pandas as pd

        return pd.DataFrame(self.columns(vehicle))

    def columns(self, vehicle: int = 0) -> dict[str, np.ndarray]:
        """One vehicle's log as named 1-D columns (those of ``log.csv``, in order)."""
        s = self.series
        i = vehicle
        H = s["H"][:, i]
        rpy = np.degrees(se3.R_to_rpy(H[:, :3, :3]))
        HD = s["HID"][:, i]
        Hc = s["H_CS"][:, i] if "H_CS" in s else H
        rpy_d = np.degrees(se3.R_to_rpy(HD[:, :3, :3]))
        vI = np.einsum("kij,kj->ki", H[:, :3, :3], s["T"][:, i, 3:])
        cols = {
            "t": s["t"],
            "x": H[:, 0, 3],
            "y": H[:, 1, 3],
            "z": H[:, 2, 3],
            "roll": rpy[:, 0],
            "pitch": rpy[:, 1],
            "yaw": rpy[:, 2],
            "vx": vI[:, 0],
            "vy": vI[:, 1],
            "vz": vI[:, 2],
            "wx": s["T"][:, i, 0],
            "wy": s["T"][:, i, 1],
            "wz": s["T"][:, i, 2],
            "x_cs": Hc[:, 0, 3],
            "y_cs": Hc[:, 1, 3],
            "z_cs": Hc[:, 2, 3],
            "x_d": HD[:, 0, 3],
            "y_d": HD[:, 1, 3],
            "z_d": HD[:, 2, 3],
            "roll_d": rpy_d[:, 0],
            "pitch_d": rpy_d[:, 1],
            "yaw_d": rpy_d[:, 2],
        }
        n = s["lam"].shape[-1]
        for k in range(n):
            cols[f"lambda_{k + 1}"] = s["lam"][:, i, k]
        for k in range(n):
            cols[f"lambda_cmd_{k + 1}"] = s["lam_cmd"][:, i, k]
        for k in range(n):
            cols[f"pwm_{k + 1}"] = s["pwm"][:, i, k]
        for k in range(n):
            cols[f"sat_low_{k + 1}"] = s["sat_lo"][:, i, k].astype(int)
        names = ["tau_x", "tau_y", "tau_z", "f_x", "f_y", "f_z"]
        for j, nm in enumerate(names):
            cols[f"W_des_{nm}"] = s["W_des"][:, i, j]
        for j, nm in enumerate(names):
            cols[f"W_act_{nm}"] = s["W_act"][:, i, j]
        for j, nm in enumerate(names):
            cols[f"dW_c_{nm}"] = s["dW"][:, i, j]
        cols["force_normal"] = s["contact"][:, i, 0]
        cols["force_measured"] = s["f_meas"][:, i]
        for j, nm in enumerate(["tx", "ty", "tz", "fx", "fy", "fz"]):
            cols[f"sensor_{nm}"] = s["ft_meas"][:, i, j]
        if "H_cl" in s:
            cols["energy"] = s["H_cl"][:, i]
            cols["H_p"] = s["H_p"][:, i]
        cols["E_kin"] = s["E_kin"][:, i]
        cols["V_wall"] = s["V_wall"][:, i]
        acc = s["acc"][:, i]
        cols["E_damp"] = acc[:, K.ACC_DAMP]
        cols["E_mismatch"] = acc[:, K.ACC_MISM]
        cols["E_saturation"] = acc[:, K.ACC_SAT]
        cols["E_contact"] = acc[:, K.ACC_CDISS]
        cols["E_wind"] = acc[:, K.ACC_WIND]
        cols["E_ext"] = acc[:, K.ACC_EXT]
        cols["E_ref"] = s["E_ref"][:, i]
        if "balance" in s:
            cols["balance"] = s["balance"][:, i]
        cols["balance_phys"] = s["balance_phys"][:, i]
        return cols

    def summary(self, vehicle: int = 0) -> dict:
        """Headline numbers of one vehicle's run (see :class:`RunStats`).

        Errors are those of the centre of stiffness Ψ_CS against the set-point
        Ψ_D (the body in motion control, the tip in interaction).
        """
        if self.stats is None:
            raise ValueError(
                "this Result has no statistics: summary() needs a Result made by Simulator.run"
            )
        return self.stats.summary(vehicle, self.reason(vehicle))

    # ------------------------------------------------------------ files
    def save(
        self,
        directory,
        *,
        vehicle: int = 0,
        scenario: dict | None = None,
        parquet: bool = False,
        mat: bool = False,
    ) -> Path:
        """Write ``log.csv`` and ``metadata.json`` (scenario, seed, version).

        ``log.csv`` holds every float exactly (shortest round-trip digits);
        ``parquet=True`` adds ``log.parquet`` (typed float64 columns);
        ``mat=True`` adds ``log.mat`` (MATLAB, one variable per column plus
        ``columns``).  The same seed writes the same files, byte for byte.
        """
        from phuav import __version__

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        import pyarrow as pa
        import pyarrow.csv as pacsv

        cols = self.columns(vehicle)
        table = _arrow_table(pa, cols)
        # pyarrow writes each float's shortest exact representation (it reads back
        # bit for bit), and is ~7x faster than pandas' to_csv
        pacsv.write_csv(table, d / "log.csv")
        if parquet:
            import pyarrow.parquet as pq

            pq.write_table(table, d / "log.parquet")
        if mat:
            from scipy.io import savemat

            data = dict(cols)
            data["columns"] = np.array(list(cols), dtype=object)
            savemat(d / "log.mat", data, do_compression=True)
        meta = dict(self.meta)
        meta.update(
            phuav_version=__version__,
            scenario=scenario if scenario is not None else self.meta.get("scenario"),
            summary=self.summary(vehicle),
            status=self.status_of(vehicle).value,
        )
        (d / "metadata.json").write_text(json.dumps(meta, indent=2, default=_json_default))
        return d

    def plot(self, vehicle: int = 0):
        """Overview figure of one vehicle's run (returns the Figure)."""
        from phuav.app.plotting import plot_overview

        return plot_overview(self, vehicle)


def _arrow_table(pa, cols: dict):
    """A pyarrow Table of 1-D numpy columns, zero-copy (``pa.table`` would import pandas)."""
    arrays = []
    for c in cols.values():
        c = np.ascontiguousarray(c)
        arrays.append(
            pa.Array.from_buffers(pa.from_numpy_dtype(c.dtype), len(c), [None, pa.py_buffer(c)])
        )
    return pa.Table.from_arrays(arrays, names=list(cols))


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


def energy_constants(veh, env, ctrl, m_hat, has_ctrl) -> dict:
    """Per-vehicle constants of :func:`derive_energies`: the kernel's packed
    vehicle rows (N, V_SIZE, gravity included), environment rows (N, E_SIZE),
    controller rows (N, C_SIZE) and the controller's mass m̂ (N,)."""
    return {
        "veh": veh,
        "env": env,
        "m_hat": np.zeros(len(veh)) if m_hat is None else np.asarray(m_hat, dtype=np.float64),
        "has_ctrl": bool(has_ctrl),
        "H_B_CS": ctrl[:, C_HCS : C_HCS + 16].reshape(-1, 4, 4) if has_ctrl else None,
    }


#: Columns of :func:`_energy_terms`'s output.
EN_KIN, EN_PHYS, EN_WALL, EN_BALP, EN_HCL, EN_BAL = range(6)


@core
def _energy_terms(H, P, acc, E_ref, Hp, veh, env, m_hat, has_ctrl, out):
    """The energies of one vehicle at one instant (J), into ``out`` (6,).

    E_kin = ½ Pᵀ I⁻¹ P and H_phys = E_kin + m g z, the Hamiltonian (14);
    V_wall = ½ k max(d, 0)²; the physical balance H_phys − E_act − E_wind −
    E_ext + E_wall_work (the port (15)–(16)); with an EB-PBC controller
    (potential ``Hp`` (33), mass m̂) H_cl = E_kin + H_p + (m − m̂) g z (20) and
    the closed-loop balance H_cl + V_wall + E_damp + E_contact − E_wind −
    E_mismatch − E_ext − E_ref, i.e. (51) and (54) integrated with the ports of
    Remark 3 (see :mod:`phuav.simulator`).  Both balances are raw: the caller
    subtracts their values at t = 0.
    """
    Jinv = local((3, 3))
    for a in range(3):
        for b in range(3):
            Jinv[a, b] = veh[K.V_JINV + 3 * a + b]
    T = local(6)
    m = veh[K.V_M]
    g = veh[K.V_G]
    _twist_into(Jinv, m, P, T)
    ek = 0.0
    for a in range(6):
        ek += P[a] * T[a]
    ek *= 0.5
    z = H[2, 3]
    hphys = ek + m * g * z
    V = 0.0
    if env[K.E_WALL] > 0.5:
        d = K._gap(env, H, veh[K.V_RE : K.V_RE + 3])
        if d > 0.0:
            V = 0.5 * env[K.E_WK] * d * d
    out[EN_KIN] = ek
    out[EN_PHYS] = hphys
    out[EN_WALL] = V
    out[EN_BALP] = hphys - acc[K.ACC_ACT] - acc[K.ACC_WIND] - acc[K.ACC_EXT] + acc[K.ACC_CWORK]
    if has_ctrl:
        hcl = ek + Hp + (m - m_hat) * g * z
        out[EN_HCL] = hcl
        out[EN_BAL] = (
            hcl
            + V
            + acc[K.ACC_DAMP]
            + acc[K.ACC_CDISS]
            - acc[K.ACC_WIND]
            - acc[K.ACC_MISM]
            - acc[K.ACC_EXT]
            - E_ref
        )
    else:
        out[EN_HCL] = np.nan
        out[EN_BAL] = np.nan


@njit(**JIT)
def _energies_series(H, P, acc, E_ref, Hp, veh, env, m_hat, has_ctrl, out):
    for k in range(H.shape[0]):
        for i in range(H.shape[1]):
            _energy_terms(
                H[k, i], P[k, i], acc[k, i], E_ref[k, i], Hp[k, i], veh[i], env[i], m_hat[i],
                has_ctrl, out[k, i],
            )  # fmt: skip


def derive_energies(s, c, potential, balance0=None) -> dict:
    """Energies and balances of logged samples (leading axis K, then N).

    ``c`` holds the constants of :func:`energy_constants`.  ``balance`` is the
    closed-loop balance of the simulator's docstring and ``balance_phys`` the
    physical one, both relative to their value at t = 0 (``balance0`` gives
    those initial values, (N,) each, when the samples do not start there).
    """
    H = np.ascontiguousarray(s["H"])
    Kn = H.shape[:2]
    has = c["has_ctrl"] and potential is not None
    Hp = np.ascontiguousarray(np.broadcast_to(potential, Kn)) if has else np.zeros(Kn)
    e = np.empty(Kn + (6,))
    _energies_series(
        H,
        np.ascontiguousarray(s["P"]),
        np.ascontiguousarray(s["acc"]),
        np.ascontiguousarray(np.broadcast_to(s["E_ref"], Kn)),
        Hp,
        c["veh"],
        c["env"],
        c["m_hat"],
        has,
        e,
    )
    out = {"E_kin": e[..., EN_KIN], "H_phys": e[..., EN_PHYS], "V_wall": e[..., EN_WALL]}
    b0 = balance0 or {}
    bp = e[..., EN_BALP]
    out["balance_phys"] = bp - b0.get("balance_phys", bp[:1])
    if has:
        out["H_p"] = Hp
        out["H_cl"] = e[..., EN_HCL]
        b = e[..., EN_BAL]
        out["balance"] = b - b0.get("balance", b[:1])
    if c["H_B_CS"] is not None:
        # the set-point is that of the centre of stiffness (the tip in interaction)
        out["H_CS"] = H @ c["H_B_CS"]
    return out


#: Columns of a :class:`RunStats` row.
(
    ST_MAXPOS,
    ST_FINPOS,
    ST_MAXATT,
    ST_FINATT,
    ST_MAXF,
    ST_FINF,
    ST_LASTBAD,
    ST_FINBAD,
    ST_ANYBAD,
    ST_MAXBAL,
    ST_MAXHCL,
    ST_TLAST,
) = range(12)
ST_SIZE = 12
POS_TOL = 0.05
ATT_TOL_DEG = 2.0


@core
def _nanmax(a, b):
    """max(a, b), NaN if either is (a diverged state shows as NaN, not as a small error)."""
    if a != a or b != b:
        return np.nan
    return a if a >= b else b


@core
def _stats_update(st, sat_time, t, H_CS, HID, force, sat_lo, sat_hi, w, has_bal, bal, Hcl):
    """Fold one sample of one vehicle into its :class:`RunStats` row ``st``.

    Errors are those of the centre of stiffness H_CS against the set-point
    HID: |p_CS − p_D| and the angle of R_Dᵀ R_CS (degrees); a rotor counts
    as saturated for ``w`` seconds when either flag is set.
    """
    e_pos = 0.0
    for a in range(3):
        d = H_CS[a, 3] - HID[a, 3]
        e_pos += d * d
    e_pos = math.sqrt(e_pos)
    Re = local((3, 3))
    for a in range(3):
        for b in range(3):
            Re[a, b] = HID[0, a] * H_CS[0, b] + HID[1, a] * H_CS[1, b] + HID[2, a] * H_CS[2, b]
    r = local(3)
    _so3_log_into(Re, r)
    e_att = math.degrees(math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]))
    st[ST_MAXPOS] = _nanmax(st[ST_MAXPOS], e_pos)
    st[ST_MAXATT] = _nanmax(st[ST_MAXATT], e_att)
    st[ST_MAXF] = _nanmax(st[ST_MAXF], force)
    st[ST_FINPOS] = e_pos
    st[ST_FINATT] = e_att
    st[ST_FINF] = force
    for k in range(sat_time.shape[0]):
        if sat_lo[k] > 0.5 or sat_hi[k] > 0.5:
            sat_time[k] += w
    bad = e_pos > POS_TOL or e_att > ATT_TOL_DEG
    if bad:
        st[ST_LASTBAD] = max(st[ST_LASTBAD], t)
        st[ST_ANYBAD] = 1.0
    st[ST_FINBAD] = 1.0 if bad else 0.0
    st[ST_TLAST] = t
    if has_bal:
        b = abs(bal)
        if not (st[ST_MAXBAL] >= b):  # NaN (no sample yet) or smaller
            st[ST_MAXBAL] = b
        h = abs(Hcl)
        if not (st[ST_MAXHCL] >= h):
            st[ST_MAXHCL] = h


class RunStats:
    """Headline numbers of N runs, folded in sample by sample by :func:`_stats_update`.

    The simulator keeps them at every controller tick, whatever it logs.
    Settling time: the first sample time after which the position error stays
    below :attr:`POS_TOL` (m) and the attitude error below :attr:`ATT_TOL_DEG`.
    """

    POS_TOL = POS_TOL
    ATT_TOL_DEG = ATT_TOL_DEG

    def __init__(self, n: int, n_rotors: int, dt: float = np.nan):
        self.rows = np.zeros((n, ST_SIZE))
        self.rows[:, ST_LASTBAD] = -np.inf
        self.rows[:, ST_MAXBAL] = np.nan
        self.rows[:, ST_MAXHCL] = np.nan
        self.sat_time = np.zeros((n, n_rotors))
        self.dt = dt

    def settling_time(self, i: int) -> float:
        r = self.rows[i]
        if not r[ST_ANYBAD]:
            return 0.0
        if r[ST_FINBAD]:
            return float("nan")
        return float(r[ST_LASTBAD] + self.dt)

    def summary(self, i: int, reason: str) -> dict:
        r = self.rows[i]
        out = {
            "reason": reason,
            "settling_time_s": self.settling_time(i),
            "max_position_error_m": float(r[ST_MAXPOS]),
            "final_position_error_m": float(r[ST_FINPOS]),
            "max_attitude_error_deg": float(r[ST_MAXATT]),
            "final_attitude_error_deg": float(r[ST_FINATT]),
            "max_force_normal_N": float(r[ST_MAXF]),
            "final_force_normal_N": float(r[ST_FINF]),
            "time_saturated_s": [float(x) for x in self.sat_time[i]],
        }
        if np.isfinite(r[ST_MAXBAL]):
            out["energy_balance_residual_J"] = float(r[ST_MAXBAL])
            out["energy_balance_relative"] = float(r[ST_MAXBAL]) / max(1.0, float(r[ST_MAXHCL]))
        return out
