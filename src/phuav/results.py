"""A run's result: time series, energies, why it ended; tables, files and plots."""

from __future__ import annotations

import enum
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _kernel as K
from . import se3

__all__ = ["Result", "Status"]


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

    # ------------------------------------------------------------ build
    @classmethod
    def from_series(
        cls, s, *, status, fail_time, vehicles, controllers, wall, potential, m_hat, g, meta
    ):
        I6 = np.stack([v.inertia for v in vehicles])
        Iinv = np.linalg.inv(I6)
        T = np.einsum("nij,knj->kni", Iinv, s["P"])
        s["E_kin"] = 0.5 * np.einsum("kni,kni->kn", s["P"], T)
        m = np.array([v.mass for v in vehicles])
        z = s["H"][..., 2, 3]
        s["H_phys"] = s["E_kin"] + m * g * z
        acc = s["acc"]
        V = np.zeros_like(z)
        if wall is not None:
            r_E = np.stack([v.H_B_E[:3, 3] for v in vehicles])
            p_tip = s["H"][..., :3, 3] + np.einsum("knij,nj->kni", s["H"][..., :3, :3], r_E)
            V = wall.storage(wall.penetration(p_tip))
        s["V_wall"] = V
        bal_phys = (
            s["H_phys"]
            - acc[..., K.ACC_ACT]
            - acc[..., K.ACC_WIND]
            - acc[..., K.ACC_EXT]
            + acc[..., K.ACC_CWORK]
        )
        s["balance_phys"] = bal_phys - bal_phys[:1]
        if potential is not None:
            s["H_p"] = potential
            s["H_cl"] = s["E_kin"] + potential + (m - m_hat) * g * z
            bal = (
                s["H_cl"]
                + V
                + acc[..., K.ACC_DAMP]
                + acc[..., K.ACC_CDISS]
                - acc[..., K.ACC_WIND]
                - acc[..., K.ACC_MISM]
                - acc[..., K.ACC_EXT]
                - s["E_ref"]
            )
            s["balance"] = bal - bal[:1]
        if controllers is not None:
            # the set-point is that of the centre of stiffness (the tip in interaction)
            H_B_CS = np.stack([c.H_B_CS for c in controllers])
            s["H_CS"] = np.einsum("knij,njl->knil", s["H"], H_B_CS)
        lim = (
            np.stack([v.thrust_min for v in vehicles]),
            np.stack([v.thrust_max for v in vehicles]),
        )
        meta = dict(meta)
        meta["vehicle"] = vehicles[0].name
        meta["n_rotors"] = vehicles[0].n_rotors
        return cls(s, status, fail_time, meta, lim)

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
        if "H_cl" in s:
            cols["energy"] = s["H_cl"][:, i]
            cols["H_p"] = s["H_p"][:, i]
        cols["E_kin"] = s["E_kin"][:, i]
        cols["V_wall"] = s["V_wall"][:, i]
        acc = s["acc"][:, i]
        cols["E_damp"] = acc[:, K.ACC_DAMP]
        cols["E_mismatch"] = acc[:, K.ACC_MISM]
        cols["E_contact"] = acc[:, K.ACC_CDISS]
        cols["E_wind"] = acc[:, K.ACC_WIND]
        cols["E_ext"] = acc[:, K.ACC_EXT]
        cols["E_ref"] = s["E_ref"][:, i]
        if "balance" in s:
            cols["balance"] = s["balance"][:, i]
        cols["balance_phys"] = s["balance_phys"][:, i]
        return pd.DataFrame(cols)

    def summary(self, vehicle: int = 0, *, pos_tol: float = 0.05, att_tol_deg: float = 2.0) -> dict:
        """Headline numbers of one vehicle's run.

        Errors are those of the centre of stiffness Ψ_CS against the set-point
        Ψ_D (the body in motion control, the tip in interaction).  Settling
        time: the first time after which the position error stays
        below ``pos_tol`` (m) and the attitude error below ``att_tol_deg``.
        """
        s = self.series
        i = vehicle
        t = s["t"]
        H = s["H_CS"][:, i] if "H_CS" in s else s["H"][:, i]
        HD = s["HID"][:, i]
        e_pos = np.linalg.norm(H[:, :3, 3] - HD[:, :3, 3], axis=-1)
        Re = np.swapaxes(HD[:, :3, :3], -1, -2) @ H[:, :3, :3]
        e_att = np.degrees(np.linalg.norm(se3.so3_log(Re), axis=-1))
        bad = (e_pos > pos_tol) | (e_att > att_tol_deg)
        if not bad.any():
            settle = 0.0
        elif bad[-1]:
            settle = float("nan")
        else:
            settle = float(t[np.nonzero(bad)[0][-1] + 1])
        dt = np.diff(t, append=t[-1])
        sat = (s["sat_lo"][:, i] | s["sat_hi"][:, i]) * dt[:, None]
        out = {
            "reason": self.reason(i),
            "settling_time_s": settle,
            "max_position_error_m": float(e_pos.max()),
            "final_position_error_m": float(e_pos[-1]),
            "max_attitude_error_deg": float(e_att.max()),
            "max_force_normal_N": float(s["contact"][:, i, 0].max()),
            "time_saturated_s": [float(x) for x in sat.sum(axis=0)],
        }
        if "balance" in s:
            scale = max(1.0, float(np.max(np.abs(s["H_cl"][:, i]))))
            out["energy_balance_residual_J"] = float(np.max(np.abs(s["balance"][:, i])))
            out["energy_balance_relative"] = out["energy_balance_residual_J"] / scale
        return out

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

        ``parquet=True`` adds ``log.parquet`` (exact float64 columns);
        ``mat=True`` adds ``log.mat`` (MATLAB, one variable per column plus
        ``columns``).  The same seed writes the same files, byte for byte.
        """
        from . import __version__

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        df = self.to_pandas(vehicle)
        df.to_csv(d / "log.csv", index=False, float_format="%.12g")
        if parquet:
            df.to_parquet(d / "log.parquet", index=False)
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
