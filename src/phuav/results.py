"""A run's result: time series, energies, why it ended; tables, files and plots."""

from __future__ import annotations

import enum
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _kernel as K
from . import se3
from .vehicle import per_vehicle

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
    def from_series(
        cls,
        s,
        *,
        status,
        fail_time,
        vehicles,
        controllers,
        wall,
        potential,
        m_hat,
        g,
        meta,
        stats=None,
        balance0=None,
    ):
        consts = energy_constants(vehicles, controllers, wall, m_hat, g)
        s.update(derive_energies(s, consts, potential, balance0))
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
        return (
            f"{st.value} at t = {self.fail_time[i]:.3f} s (log kept up to t = {self.t[-1]:.3f} s)"
        )

    # ------------------------------------------------------------ tables
    def to_pandas(self, vehicle: int = 0):
        """One vehicle's log as a DataFrame (the columns of ``log.csv``)."""
        import pandas as pd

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
        return pd.DataFrame(cols)

    def summary(self, vehicle: int = 0) -> dict:
        """Headline numbers of one vehicle's run (see :class:`RunStats`).

        Errors are those of the centre of stiffness Ψ_CS against the set-point
        Ψ_D (the body in motion control, the tip in interaction).
        """
        st = self.stats
        if st is None:
            st = RunStats.of_series(self.series)
        return st.summary(vehicle, self.reason(vehicle))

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
        from . import __version__

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        import pyarrow as pa
        import pyarrow.csv as pacsv

        df = self.to_pandas(vehicle)
        table = pa.Table.from_pandas(df, preserve_index=False)
        # pyarrow writes each float's shortest exact representation (it reads back
        # bit for bit), and is ~7x faster than pandas' to_csv
        pacsv.write_csv(table, d / "log.csv")
        if parquet:
            import pyarrow.parquet as pq

            pq.write_table(table, d / "log.parquet")
        if mat:
            from scipy.io import savemat

            data = {c: df[c].to_numpy() for c in df.columns}
            data["columns"] = np.array(list(df.columns), dtype=object)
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
        from .plotting import plot_overview

        return plot_overview(self, vehicle)


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


def energy_constants(vehicles, controllers, wall, m_hat, g) -> dict:
    """Per-vehicle constants of :func:`derive_energies`, gathered once."""
    return {
        "I6inv": np.linalg.inv(per_vehicle(vehicles, lambda v: v.inertia)),
        "m": per_vehicle(vehicles, lambda v: v.mass),
        "r_E": per_vehicle(vehicles, lambda v: v.H_B_E[:3, 3]),
        "H_B_CS": None if controllers is None else per_vehicle(controllers, lambda c: c.H_B_CS),
        "m_hat": m_hat,
        "g": g,
        "wall": wall,
    }


def derive_energies(s, c, potential, balance0=None) -> dict:
    """Energies and balances of logged samples (leading axis K, then N).

    ``c`` holds the constants of :func:`energy_constants`.  ``balance`` is the
    closed-loop balance of the simulator's docstring and ``balance_phys`` the
    physical one, both relative to their value at t = 0 (``balance0`` gives
    those initial values when the samples do not start there).
    """
    out = {}
    T = (c["I6inv"] @ s["P"][..., None])[..., 0]
    out["E_kin"] = 0.5 * np.sum(s["P"] * T, axis=-1)
    m, g, wall = c["m"], c["g"], c["wall"]
    z = s["H"][..., 2, 3]
    out["H_phys"] = out["E_kin"] + m * g * z
    acc = s["acc"]
    V = np.zeros_like(z)
    if wall is not None:
        p_tip = s["H"][..., :3, 3] + (s["H"][..., :3, :3] @ c["r_E"][..., None])[..., 0]
        V = wall.storage(wall.penetration(p_tip))
    out["V_wall"] = V
    bal_phys = (
        out["H_phys"]
        - acc[..., K.ACC_ACT]
        - acc[..., K.ACC_WIND]
        - acc[..., K.ACC_EXT]
        + acc[..., K.ACC_CWORK]
    )
    b0 = balance0 or {}
    out["balance_phys"] = bal_phys - b0.get("balance_phys", bal_phys[:1])
    if potential is not None:
        out["H_p"] = potential
        out["H_cl"] = out["E_kin"] + potential + (m - c["m_hat"]) * g * z
        bal = (
            out["H_cl"]
            + V
            + acc[..., K.ACC_DAMP]
            + acc[..., K.ACC_CDISS]
            - acc[..., K.ACC_WIND]
            - acc[..., K.ACC_MISM]
            - acc[..., K.ACC_EXT]
            - s["E_ref"]
        )
        out["balance"] = bal - b0.get("balance", bal[:1])
    if c["H_B_CS"] is not None:
        # the set-point is that of the centre of stiffness (the tip in interaction)
        out["H_CS"] = s["H"] @ c["H_B_CS"]
    return out


class RunStats:
    """Running headline numbers of N runs, updated with blocks of samples.

    One implementation serves both a full log (one update with all samples)
    and a run that keeps no log (an update per tick, ``record="summary"``).
    Settling time: the first sample time after which the position error stays
    below :attr:`POS_TOL` (m) and the attitude error below :attr:`ATT_TOL_DEG`.
    """

    POS_TOL = 0.05
    ATT_TOL_DEG = 2.0

    def __init__(self, n: int, n_rotors: int):
        self.max_pos = np.zeros(n)
        self.final_pos = np.zeros(n)
        self.max_att = np.zeros(n)
        self.final_att = np.zeros(n)
        self.max_force = np.zeros(n)
        self.final_force = np.zeros(n)
        self.sat_time = np.zeros((n, n_rotors))
        self.last_bad = np.full(n, -np.inf)  # time of the last bad sample
        self.final_bad = np.zeros(n, dtype=bool)
        self.any_bad = np.zeros(n, dtype=bool)
        self.t_last = 0.0
        self.max_balance = np.full(n, np.nan)
        self.max_H_cl = np.full(n, np.nan)
        self.dt = np.nan

    def update(self, t, H_CS, HID, force, sat, dt, balance=None, H_cl=None):
        """Fold in samples: t (K,), poses (K, N, 4, 4), force (K, N), sat (K, N, n)."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        e_pos = np.linalg.norm(H_CS[..., :3, 3] - HID[..., :3, 3], axis=-1)
        Re = np.swapaxes(HID[..., :3, :3], -1, -2) @ H_CS[..., :3, :3]
        e_att = np.degrees(np.linalg.norm(se3.so3_log(Re), axis=-1))
        self.max_pos = np.maximum(self.max_pos, e_pos.max(axis=0))
        self.max_att = np.maximum(self.max_att, e_att.max(axis=0))
        self.max_force = np.maximum(self.max_force, force.max(axis=0))
        self.final_pos, self.final_att, self.final_force = e_pos[-1], e_att[-1], force[-1]
        w = np.broadcast_to(dt, t.shape)
        self.sat_time += np.einsum("kni,k->ni", sat.astype(np.float64), w)
        bad = (e_pos > self.POS_TOL) | (e_att > self.ATT_TOL_DEG)
        tb = np.where(bad, t[:, None], -np.inf).max(axis=0)
        self.last_bad = np.maximum(self.last_bad, tb)
        self.any_bad |= bad.any(axis=0)
        self.final_bad = bad[-1]
        self.t_last = float(t[-1])
        self.dt = float(np.mean(dt)) if np.size(dt) else self.dt
        if balance is not None:
            mb = np.abs(balance).max(axis=0)
            self.max_balance = np.fmax(self.max_balance, mb)
            self.max_H_cl = np.fmax(self.max_H_cl, np.abs(H_cl).max(axis=0))

    @classmethod
    def of_series(cls, s) -> RunStats:
        t = s["t"]
        N, n = s["sat_lo"].shape[1:]
        st = cls(N, n)
        dt = np.diff(t, append=t[-1])
        H = s["H_CS"] if "H_CS" in s else s["H"]
        st.update(
            t,
            H,
            s["HID"],
            s["contact"][..., 0],
            s["sat_lo"] | s["sat_hi"],
            dt,
            s.get("balance"),
            s.get("H_cl"),
        )
        st.dt = float(t[1] - t[0]) if len(t) > 1 else np.nan
        return st

    def settling_time(self, i: int) -> float:
        if not self.any_bad[i]:
            return 0.0
        if self.final_bad[i]:
            return float("nan")
        return float(self.last_bad[i] + self.dt)

    def summary(self, i: int, reason: str) -> dict:
        out = {
            "reason": reason,
            "settling_time_s": self.settling_time(i),
            "max_position_error_m": float(self.max_pos[i]),
            "final_position_error_m": float(self.final_pos[i]),
            "max_attitude_error_deg": float(self.max_att[i]),
            "final_attitude_error_deg": float(self.final_att[i]),
            "max_force_normal_N": float(self.max_force[i]),
            "final_force_normal_N": float(self.final_force[i]),
            "time_saturated_s": [float(x) for x in self.sat_time[i]],
        }
        if np.isfinite(self.max_balance[i]):
            out["energy_balance_residual_J"] = float(self.max_balance[i])
            out["energy_balance_relative"] = float(self.max_balance[i]) / max(
                1.0, float(self.max_H_cl[i])
            )
        return out
