"""A run's result: time series, energies, why it ended; tables, files and plots."""

from __future__ import annotations

import enum
import hashlib
import json
import math
import os
import re
import shutil
import tempfile
from collections import namedtuple
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from phuav._jit import JIT, core, local
from phuav._layout import Layout
from phuav.lie import se3
from phuav.lie.se3 import _pose_error_into
from phuav.model.dynamics import _kinetic_into
from phuav.model.environment import E_SIZE, E, _gap, _wall_withdrawn
from phuav.model.vehicle import per_vehicle
from phuav.sim import kernel as K

__all__ = [
    "Result",
    "RunStats",
    "Status",
    "LOG_COLUMNS",
    "column_names",
    "describe_column",
    "derive_energies",
    "energy_constants",
    "contact_loss_metrics",
    "observer_metrics",
    "observer_normal_force",
    "provenance",
]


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


@dataclass(frozen=True)
class Column:
    """One declared column (or family of columns) of ``log.csv``.

    ``name`` may hold ``{k}`` (one column per rotor, k = 1 … n), ``{name}``
    (one per entry of the controller's state) or ``{axis}`` (one per entry of
    ``axes``)."""

    name: str
    unit: str
    doc: str
    axes: tuple[str, ...] = ()

    def names(self, n_rotors: int, state: tuple[str, ...] = ()) -> list[str]:
        if "{k}" in self.name:
            return [self.name.format(k=k + 1) for k in range(n_rotors)]
        if "{name}" in self.name:
            return [self.name.format(name=s) for s in state]
        if "{axis}" in self.name:
            return [self.name.format(axis=a) for a in self.axes]
        return [self.name]

    @property
    def pattern(self) -> str:
        """A regular expression matching this column's names."""
        alts = "|".join(map(re.escape, self.axes)) or "x"
        parts = re.split(r"(\{k\}|\{name\}|\{axis\})", self.name)
        sub = {"{k}": r"\d+", "{name}": r"\w+", "{axis}": f"(?:{alts})"}
        return "".join(sub.get(s, re.escape(s)) for s in parts)


_W = ("tau_x", "tau_y", "tau_z", "f_x", "f_y", "f_z")
#: Every column of ``log.csv`` (and of :meth:`Result.columns`), in order: the one
#: declaration behind the CSV header, the units in ``metadata.json`` and the
#: report's legend.  ``energy``/``H_p``/``balance`` appear only with a controller
#: that declares its energy.
LOG_COLUMNS = (
    Column("t", "s", "time"),
    Column("{axis}", "m", "position of the centre of mass Ψ_B in the inertial frame Ψ_I",
           ("x", "y", "z")),
    Column("{axis}", "deg", "attitude of Ψ_B, roll-pitch-yaw (ZYX) angles",
           ("roll", "pitch", "yaw")),
    Column("{axis}", "m/s", "linear velocity of the centre of mass in Ψ_I", ("vx", "vy", "vz")),
    Column("{axis}", "rad/s", "angular velocity in the body frame Ψ_B", ("wx", "wy", "wz")),
    Column("{axis}_cs", "m", "position of the centre of stiffness Ψ_CS (the tip in interaction)",
           ("x", "y", "z")),
    Column("{axis}_d", "m", "desired position (set-point) of the centre of stiffness Ψ_CS",
           ("x", "y", "z")),
    Column("{axis}_d", "deg", "desired attitude (set-point), roll-pitch-yaw",
           ("roll", "pitch", "yaw")),
    Column("lambda_{k}", "N", "actual thrust of rotor k, after the motor lag"),
    Column("lambda_cmd_{k}", "N", "commanded thrust of rotor k"),
    Column("pwm_{k}", "%", "commanded PWM of rotor k"),
    Column("sat_low_{k}", "flag", "1 while rotor k is held at its lower (idle) thrust limit"),
    Column("W_des_{axis}", "N m, N", "desired wrench of the controller in Ψ_B", _W),
    Column("W_act_{axis}", "N m, N", "wrench the rotors actually produce in Ψ_B", _W),
    Column("dW_c_{axis}", "N m, N",
           "ΔW_c = achieved − desired wrench, the actuation mismatch (Remark 3)", _W),
    Column("force_normal", "N", "true normal contact force of the wall on the tip"),
    Column("force_measured", "N", "normal force read by the wall's force/torque sensor"),
    Column("sensor_{axis}", "N m, N",
           "the wall sensor's 6-axis reading: wrench of the tip on the wall at the wall's point, "
           "Ψ_I axes, with its noise, bias and filter", ("tx", "ty", "tz", "fx", "fy", "fz")),
    Column("W_est_{axis}", "N m, N", "the external-wrench observer's estimate of the wrench the "
           "environment applies to the vehicle, Ψ_B, at the centre of mass (with an observer)",
           _W),
    Column("energy", "J", "closed-loop energy H_cl = kinetic + controller potential "
           "+ (m − m̂) g z"),
    Column("H_p", "J", "potential energy of the controller (the EB-PBC's spring H_p (33))"),
    Column("E_kin", "J", "kinetic energy of the vehicle"),
    Column("V_wall", "J", "elastic energy stored in the wall"),
    Column("E_damp", "J", "energy dissipated by the controller's damping (∫ Tᵀ K_d T dt for "
           "the EB-PBC)"),
    Column("E_mismatch", "J", "∫ Tᵀ (W_act − W_cl) dt: work of the difference between the "
           "rotors' wrench and the continuous law at the true state (ΔW_c from saturation, "
           "hold, motor lag, sensing)"),
    Column("E_saturation", "J", "∫ Tᵀ ΔW_c dt: the part of E_mismatch due to the allocation's "
           "clipping"),
    Column("E_contact", "J", "energy dissipated by the contact (damping and friction)"),
    Column("E_wind", "J", "work done by the wind"),
    Column("E_ext", "J", "work done by other external wrenches"),
    Column("E_ref", "J", "energy injected by moving the set-point (or the controller's state)"),
    Column("ctrl_{name}", "", "the controller's own state, entry {name}"),
    Column("balance", "J", "closed-loop energy-balance residual (zero up to integration error)"),
    Column("balance_phys", "J", "physical energy-balance residual (kinetic + gravity, "
           "actuators)"),
)  # fmt: skip


def _present(c, with_energy: bool, with_observer: bool) -> bool:
    """Whether column family ``c`` is in a log: the energy columns need a
    controller that declares its energy, W_est an observer."""
    if c.name in ("energy", "H_p", "balance"):
        return with_energy
    return with_observer or c.name != "W_est_{axis}"


def column_names(n_rotors: int, state=(), with_energy=True, with_observer=False) -> list[str]:
    """The names of the columns of ``log.csv``, in order (see :data:`LOG_COLUMNS`)."""
    out = []
    for c in LOG_COLUMNS:
        if _present(c, with_energy, with_observer):
            out.extend(c.names(n_rotors, tuple(state)))
    return out


def column_units(n_rotors: int, state=(), with_energy=True, with_observer=False) -> dict:
    """Each column's unit, by name."""
    return {
        n: c.unit
        for c in LOG_COLUMNS
        if _present(c, with_energy, with_observer)
        for n in c.names(n_rotors, tuple(state))
    }


def describe_column(name: str) -> tuple[str, str] | None:
    """(meaning, unit) of a column name, or None if none is declared."""
    for c in LOG_COLUMNS:
        if re.fullmatch(c.pattern, name):
            return c.doc, c.unit
    return None


@dataclass
class Result:
    """Time series of a simulation, time-major: ``series[name]`` is (K, N, ...).

    Fields of ``series``: ``t`` (K,), ``H`` pose, ``T`` body twist (ω, v),
    ``HID`` set-point, ``lam``/``lam_cmd`` actual/commanded thrusts (N),
    ``pwm`` commanded PWM %, ``W_des`` desired wrench, ``W_act`` achieved
    rotor wrench, ``dW`` ΔW_c (Remark 3), ``acc`` energy integrals (see
    :mod:`phuav.sim.kernel`), ``contact`` (F_n, wall power, dissipation, wind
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

    def end_time(self, i: int = 0) -> float:
        """The time (s) vehicle i's run ended: the end of the run, or the tick at
        which its state was found diverged (a batch may have run on)."""
        if self.status_of(i) is Status.FINISHED:
            return float(self.t[-1])
        return float(self.fail_time[i])

    def reason(self, i: int = 0, *, alone: bool = False) -> str:
        """Why vehicle i's run ended, as a sentence (``alone``: as if it had been
        run alone, without what the rest of its batch did after)."""
        st = self.status_of(i)
        if st is Status.FINISHED:
            return f"finished at t = {self.t[-1]:.3f} s"
        tf = float(self.fail_time[i])
        later = self.t[-1] > tf + 1e-9
        kept = tf if alone else float(self.t[-1])
        return f"{st.value} at t = {tf:.3f} s (" + (
            f"logged up to then; the batch ran to t = {self.t[-1]:.3f} s)"
            if later and not alone
            else f"log kept up to t = {kept:.3f} s)"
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
        if "W_est" in s:
            for j, nm in enumerate(names):
                cols[f"W_est_{nm}"] = s["W_est"][:, i, j]
        if "H_cl" in s:
            cols["energy"] = s["H_cl"][:, i]
            cols["H_p"] = s["H_p"][:, i]
        cols["E_kin"] = s["E_kin"][:, i]
        cols["V_wall"] = s["V_wall"][:, i]
        acc = s["acc"][:, i]
        cols["E_damp"] = acc[:, K.A.E_damp]
        cols["E_mismatch"] = acc[:, K.A.E_mismatch]
        cols["E_saturation"] = acc[:, K.A.E_saturation]
        cols["E_contact"] = acc[:, K.A.E_contact]
        cols["E_wind"] = acc[:, K.A.E_wind]
        cols["E_ext"] = acc[:, K.A.E_ext]
        cols["E_ref"] = s["E_ref"][:, i]
        for j, nm in enumerate(self.meta.get("controller_state", ())):
            cols[f"ctrl_{nm}"] = s["x_ctrl"][:, i, j]
        if "balance" in s:
            cols["balance"] = s["balance"][:, i]
        cols["balance_phys"] = s["balance_phys"][:, i]
        declared = column_names(n, self.meta.get("controller_state", ()), "H_cl" in s, "W_est" in s)
        if list(cols) != declared:  # a column added here must be declared in LOG_COLUMNS
            raise RuntimeError(
                f"log columns differ from LOG_COLUMNS: {sorted(set(cols) ^ set(declared))}"
            )
        return cols

    def units(self, vehicle: int = 0) -> dict[str, str]:
        """The unit of each column of :meth:`columns` (from :data:`LOG_COLUMNS`)."""
        n = self.series["lam"].shape[-1]
        s = self.series
        return column_units(n, self.meta.get("controller_state", ()), "H_cl" in s, "W_est" in s)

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
        if d.exists() and not d.is_dir():
            raise FileExistsError(f"{d} is a file, not a folder: give --out a folder")
        d.mkdir(parents=True, exist_ok=True)
        import pyarrow as pa
        import pyarrow.csv as pacsv

        # written whole or not at all: the files go to a scratch folder inside d,
        # the old metadata.json goes first (a new log never sits beside an old
        # run's metadata), the new files are renamed in, metadata.json last, and
        # it names the files it belongs to with their sizes and SHA-256
        tmp = Path(tempfile.mkdtemp(prefix=".partial-", dir=d))
        try:
            cols = self.columns(vehicle)
            table = _arrow_table(pa, cols)
            # pyarrow writes each float's shortest exact representation (it reads back
            # bit for bit), and is ~7x faster than pandas' to_csv
            pacsv.write_csv(table, tmp / "log.csv")
            if parquet:
                import pyarrow.parquet as pq

                pq.write_table(table, tmp / "log.parquet")
            if mat:
                from scipy.io import savemat

                data = dict(cols)
                data["columns"] = np.array(list(cols), dtype=object)
                savemat(tmp / "log.mat", data, do_compression=True)
            meta = dict(self.meta)
            meta.update(
                columns=self.units(vehicle),
                phuav_version=__version__,
                provenance=provenance(),
                scenario=scenario if scenario is not None else self.meta.get("scenario"),
                summary=self.summary(vehicle),
                status=self.status_of(vehicle).value,
                files={p.name: file_record(p) for p in sorted(tmp.iterdir())},
            )
            (tmp / "metadata.json").write_text(json.dumps(meta, indent=2, default=_json_default))
            (d / "metadata.json").unlink(missing_ok=True)
            for name in ("log.parquet", "log.mat"):  # a previous run's, not rewritten now
                if not (tmp / name).exists():
                    (d / name).unlink(missing_ok=True)
            # on disk before any rename (a power cut must not leave renamed but
            # empty files), then renamed in, metadata.json last, and the folder synced
            for p in tmp.iterdir():
                _fsync(p)
            for p in sorted(tmp.iterdir(), key=lambda p: p.name == "metadata.json"):
                os.replace(p, d / p.name)
            _fsync(d)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return d

    def plot(self, vehicle: int = 0):
        """Overview figure of one vehicle's run (returns the Figure)."""
        from phuav.app.plotting import plot_overview

        return plot_overview(self, vehicle)


def _fsync(path) -> None:
    """Flush a file (or a folder's entries) to the disk, where the OS allows it."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # a folder on a platform or file system that cannot sync one
        pass
    finally:
        os.close(fd)


def file_record(path) -> dict:
    """``{"bytes": size, "sha256": hex}`` of a file, as ``metadata.json`` lists it."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return {"bytes": Path(path).stat().st_size, "sha256": h.hexdigest()}


def check_files(directory, meta: dict) -> None:
    """Refuse, in one line, a run folder whose files are not the ones its
    ``metadata.json`` was written with (an interrupted or a mixed write)."""
    d = Path(directory)
    for name, rec in (meta.get("files") or {}).items():
        p = d / name
        if not p.is_file():
            raise ValueError(f"{d}: {name} is missing, but metadata.json lists it; rerun the run")
        got = file_record(p)
        if got != rec:
            what = "size" if got["bytes"] != rec.get("bytes") else "SHA-256"
            raise ValueError(
                f"{d}: {name} does not belong to this metadata.json (its {what} differs: "
                "written by another run, changed or cut short); rerun the run"
            )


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


def energy_constants(veh, env, m_hat, has_energy, H_B_CS) -> dict:
    """Per-vehicle constants of :func:`derive_energies`: the kernel's packed
    VEHICLE rows (N, ·, gravity included), ENV rows (N, ·), the controller's
    gravity-compensation mass m̂ (N,) and its centre of stiffness (N, 4, 4)."""
    return {
        "veh": veh,
        "env": env,
        "m_hat": np.zeros(len(veh)) if m_hat is None else np.asarray(m_hat, dtype=np.float64),
        "has_ctrl": bool(has_energy),
        "H_B_CS": H_B_CS,
    }


#: What :func:`_energy_terms` needs of the controller: E_ref, its potential V_c
#: (``Hp``), its gravity-compensation mass m̂, and whether it declared its energy.
EnergyInputs = namedtuple("EnergyInputs", ["E_ref", "Hp", "m_hat", "energy"])


#: The output of :func:`_energy_terms` (J).
ENERGY = Layout(
    "energy",
    [
        ("E_kin", 1, "J", "½ Pᵀ I⁻¹ P"),
        ("H_phys", 1, "J", "the Hamiltonian (14)"),
        ("V_wall", 1, "J", "½ k d² stored in the wall"),
        ("balance_phys", 1, "J", "physical balance (raw)"),
        ("H_cl", 1, "J", "closed-loop energy"),
        ("balance", 1, "J", "closed-loop balance (raw)"),
    ],
)
EN = ENERGY.idx
ENERGY_SIZE = ENERGY.size


@core
def _energy_terms(H, P, acc, veh, env, c, out):
    """The energies of one vehicle at one instant (J), into ``out`` (6,).

    E_kin = ½ Pᵀ I⁻¹ P and H_phys = E_kin + m g z, the Hamiltonian (14);
    V_wall = ½ k max(d, 0)²; the physical balance H_phys − E_act − E_wind −
    E_ext + E_wall_work (the port (15)–(16)); with a controller that declares
    its energy (``c``, :data:`EnergyInputs`: potential V_c, H_p (33) for the
    EB-PBC, and mass m̂) H_cl = E_kin + V_c + (m − m̂) g z (20) and
    the closed-loop balance H_cl + V_wall + E_damp + E_contact − E_wind −
    E_mismatch − E_ext − E_ref, i.e. (51) and (54) integrated with the ports of
    Remark 3 (see :mod:`phuav.simulator`).  Both balances are raw: the caller
    subtracts their values at t = 0.
    """
    Jinv = local((3, 3))
    K._jinv(veh, Jinv)
    T = local(6)
    m = veh[K.V.m]
    g = veh[K.V.g]
    ek = _kinetic_into(Jinv, m, P, T)
    z = H[2, 3]
    hphys = ek + m * g * z  # (14), as dynamics._hamiltonian
    V = 0.0
    if env[E.wall] > 0.5:
        d = _gap(env, H, veh[K.V.r_E : K.V.r_E + 3])
        if d > 0.0:
            V = 0.5 * env[E.k] * d * d
    out[EN.E_kin] = ek
    out[EN.H_phys] = hphys
    out[EN.V_wall] = V
    A = K.A
    out[EN.balance_phys] = hphys - acc[A.E_act] - acc[A.E_wind] - acc[A.E_ext] + acc[A.E_wall_work]
    if c.energy:
        hcl = ek + c.Hp + (m - c.m_hat) * g * z
        out[EN.H_cl] = hcl
        out[EN.balance] = (
            hcl
            + V
            + acc[A.E_damp]
            + acc[A.E_contact]
            - acc[A.E_wind]
            - acc[A.E_mismatch]
            - acc[A.E_ext]
            - c.E_ref
        )
    else:
        out[EN.H_cl] = np.nan
        out[EN.balance] = np.nan


@njit(**JIT)
def _energies_series(t, H, P, acc, E_ref, Hp, veh, env, m_hat, has_ctrl, out):
    """:func:`_energy_terms` of every sample; ``env`` the rows as the run began
    (a wall withdrawn at ``until`` is absent from the samples at t ≥ until,
    as in the loop)."""
    gone = local(E_SIZE)
    for k in range(H.shape[0]):
        for i in range(H.shape[1]):
            c = EnergyInputs(E_ref[k, i], Hp[k, i], m_hat[i], has_ctrl)
            e = env[i]
            if _wall_withdrawn(e, t[k]):
                for j in range(E_SIZE):
                    gone[j] = e[j]
                gone[E.wall] = 0.0
                e = gone
            _energy_terms(H[k, i], P[k, i], acc[k, i], veh[i], e, c, out[k, i])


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
    e = np.empty(Kn + (ENERGY.size,))
    _energies_series(
        np.ascontiguousarray(s["t"], dtype=np.float64),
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
    out = {"E_kin": e[..., EN.E_kin], "H_phys": e[..., EN.H_phys], "V_wall": e[..., EN.V_wall]}
    b0 = balance0 or {}
    bp = e[..., EN.balance_phys]
    out["balance_phys"] = bp - b0.get("balance_phys", bp[:1])
    if has:
        out["H_p"] = Hp
        out["H_cl"] = e[..., EN.H_cl]
        b = e[..., EN.balance]
        out["balance"] = b - b0.get("balance", b[:1])
    if c["H_B_CS"] is not None:
        # the set-point is that of the centre of stiffness (the tip in interaction)
        out["H_CS"] = H @ c["H_B_CS"]
    return out


def _cpu() -> dict:
    """The processor and the target numba compiles for: the same seed gives the
    same run bit for bit on one CPU and build, but another CPU's compiled code can
    round differently (README, "When a vehicle is lost is chaotic")."""
    import platform

    import llvmlite.binding as ll
    import numba

    model = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:  # Linux: the model name platform does not give
            model = next((ln.split(":", 1)[1].strip() for ln in f
                          if ln.startswith("model name")), model)  # fmt: skip
    except OSError:
        pass
    try:
        feats = ll.get_host_cpu_features()
    except RuntimeError:  # llvmlite: "not supported" on some hosts; a run must not fail on it
        feats = {}
    simd = [k for k in ("sse4.2", "avx", "avx2", "fma", "avx512f", "neon", "sve") if feats.get(k)]
    return {"model": model or platform.machine(),
            "numba_target": numba.config.CPU_NAME or ll.get_host_cpu_name(),
            "simd": " ".join(simd)}  # fmt: skip


def provenance() -> dict:
    """Where a result came from: versions, the checkout's commit (with a dirty
    flag) when phuav runs from one, the platform and the CPU (numba's code is
    compiled for it), the command line, the UTC time and the numba cache in use."""
    import datetime
    import platform
    import subprocess
    import sys

    import numba

    from phuav import __version__
    from phuav._jit import cache_state

    out = {
        "phuav_version": __version__,
        "git_commit": None,
        "git_dirty": None,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "platform": platform.platform(),
        "cpu": _cpu(),
        "command": list(sys.argv),
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    root = Path(__file__).resolve().parents[3]  # src/phuav/sim/results.py -> the checkout
    if (root / ".git").exists():
        try:
            git = ["git", "-C", str(root)]

            def run(*a):
                return subprocess.run(git + list(a), capture_output=True, text=True, timeout=5)

            out["git_commit"] = run("rev-parse", "HEAD").stdout.strip() or None
            status = run("status", "--porcelain", "--untracked-files=no").stdout
            out["git_dirty"] = bool(status.strip())
        except (OSError, subprocess.SubprocessError):
            pass
    d, n = cache_state()
    out["numba_cache"] = {"dir": d, "compiled_kernels": n}
    return out


def contact_loss_metrics(result, until, point, normal, r_E, vehicle: int = 0) -> dict:
    """What a contact loss (a wall withdrawn at ``until``, s) did to one vehicle.

    ``point``, ``normal`` (unit, out of the wall) the wall's plane, ``r_E`` the
    tip in Ψ_B.  Returns the controller's spring energy H_p and the kinetic
    energy just before the loss (J; H_p NaN without one), the peak speed of the
    CoM (m/s) and peak kinetic energy (J) after it, and the tip's overshoot:
    its largest depth past the lost wall's plane (m).  Needs a full log.
    """
    t = result.t
    after = t >= until
    if not after.any() or after.all():
        raise ValueError(f"the log does not cover the contact loss at t = {until} s")
    df = result.to_pandas(vehicle)
    H = result.series["H"][:, vehicle]
    tip = H[:, :3, 3] + np.einsum("kab,b->ka", H[:, :3, :3], np.asarray(r_E, dtype=np.float64))
    depth = (np.asarray(point) - tip) @ np.asarray(normal)
    speed = np.sqrt(df["vx"] ** 2 + df["vy"] ** 2 + df["vz"] ** 2).to_numpy()
    k = int(np.argmax(after)) - 1  # the last sample before the loss
    return {
        "t_loss_s": float(until),
        "spring_energy_before_J": float(df["H_p"].iloc[k]) if "H_p" in df else float("nan"),
        "kinetic_energy_before_J": float(df["E_kin"].iloc[k]),
        "peak_speed_after_m_s": float(speed[after].max()),
        "peak_kinetic_energy_after_J": float(df["E_kin"].to_numpy()[after].max()),
        "overshoot_past_wall_m": float(max(depth[after].max(), 0.0)),
    }


def observer_normal_force(result, normal, vehicle: int = 0) -> np.ndarray:
    """The external-wrench observer's normal force F̂_n = n · R f̂ at each logged
    tick: its force estimate (``W_est``, Ψ_B) rotated to Ψ_I with the logged
    attitude and projected on a wall's ``normal`` (unit, out of the wall)."""
    s = result.series
    if "W_est" not in s:
        raise ValueError("the run has no external-wrench observer (sensing.observer)")
    R = s["H"][:, vehicle, :3, :3]
    return np.einsum("kab,kb->ka", R, s["W_est"][:, vehicle, 3:]) @ np.asarray(normal)


def observer_metrics(result, normal, plateau_from: float, vehicle: int = 0) -> dict:
    """The external-wrench observer's normal force against the wall's true one.

    The estimate (``W_est``, Ψ_B at the CoM) is rotated to Ψ_I with the logged
    attitude and projected on the wall's ``normal`` (unit, out of the wall):
    F̂_n = n · R f̂.  Returns its RMS and mean error (N) for t ≥ ``plateau_from``
    (the plateau), and its lag behind the true force on the ramp before it (s):
    the mean error over the ticks of contact (F_n > 1 N) up to 10 s before the
    plateau, divided by the force's rate there (a linear fit); for a
    first-order lag tracking a ramp that is its time constant, plus the sensing
    latency.  Needs a full log of a run with an observer.
    """
    t = result.t
    F = result.series["contact"][:, vehicle, 0]
    err = observer_normal_force(result, normal, vehicle) - F
    on = t >= plateau_from
    ramp = (t < plateau_from - 10.0) & (F > 1.0)
    if not on.any() or ramp.sum() < 10:
        raise ValueError(f"the log has no plateau after t = {plateau_from} s or no ramp before")
    rate = np.polyfit(t[ramp], F[ramp], 1)[0]
    return {
        "rms_error_N": float(np.sqrt(np.mean(err[on] ** 2))),
        "mean_error_N": float(np.mean(err[on])),
        "ramp_lag_s": float(-np.mean(err[ramp]) / rate),
        "ramp_rate_N_s": float(rate),
    }


#: A :class:`RunStats` row, one per vehicle.
STATS = Layout(
    "stats",
    [
        ("max_pos", 1, "m", "largest position error"),
        ("fin_pos", 1, "m", "last position error"),
        ("max_att", 1, "deg", "largest attitude error"),
        ("fin_att", 1, "deg", "last attitude error"),
        ("max_force", 1, "N", "largest normal contact force"),
        ("fin_force", 1, "N", "last normal contact force"),
        ("last_bad", 1, "s", "last time an error was beyond the tolerances"),
        ("fin_bad", 1, "flag", "the last sample was beyond them"),
        ("any_bad", 1, "flag", "some sample was beyond them"),
        ("max_bal", 1, "J", "largest |closed-loop balance residual|"),
        ("max_hcl", 1, "J", "largest |H_cl|"),
        ("t_last", 1, "s", "time of the last sample"),
    ],
)
ST = STATS.idx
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
    d = local(3)
    r = local(3)
    _pose_error_into(H_CS, HID, d, r)
    e_pos = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    e_att = math.degrees(math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]))
    st[ST.max_pos] = _nanmax(st[ST.max_pos], e_pos)
    st[ST.max_att] = _nanmax(st[ST.max_att], e_att)
    st[ST.max_force] = _nanmax(st[ST.max_force], force)
    st[ST.fin_pos] = e_pos
    st[ST.fin_att] = e_att
    st[ST.fin_force] = force
    for k in range(sat_time.shape[0]):
        if sat_lo[k] > 0.5 or sat_hi[k] > 0.5:
            sat_time[k] += w
    bad = e_pos > POS_TOL or e_att > ATT_TOL_DEG
    if bad:
        st[ST.last_bad] = max(st[ST.last_bad], t)
        st[ST.any_bad] = 1.0
    st[ST.fin_bad] = 1.0 if bad else 0.0
    st[ST.t_last] = t
    if has_bal:
        b = abs(bal)
        if not (st[ST.max_bal] >= b):  # NaN (no sample yet) or smaller
            st[ST.max_bal] = b
        h = abs(Hcl)
        if not (st[ST.max_hcl] >= h):
            st[ST.max_hcl] = h


class RunStats:
    """Headline numbers of N runs, folded in sample by sample by :func:`_stats_update`.

    The simulator keeps them at every controller tick, whatever it logs.
    Settling time: how long after ``t_from`` (the set-point's last move: its
    last keyframe; 0 for a fixed one) the position error comes to stay below
    :attr:`POS_TOL` (m) and the attitude error below :attr:`ATT_TOL_DEG`; 0 if
    it never left them after ``t_from``, NaN if it is beyond them at the end
    or the run ends before ``t_from``.
    """

    POS_TOL = POS_TOL
    ATT_TOL_DEG = ATT_TOL_DEG

    def __init__(self, n: int, n_rotors: int, dt: float = np.nan, t_from: float = 0.0):
        self.rows = np.zeros((n, STATS.size))
        self.rows[:, ST.last_bad] = -np.inf
        self.rows[:, ST.max_bal] = np.nan
        self.rows[:, ST.max_hcl] = np.nan
        self.sat_time = np.zeros((n, n_rotors))
        self.dt = dt
        self.t_from = float(t_from)

    def settling_time(self, i: int) -> float:
        r = self.rows[i]
        if r[ST.t_last] < self.t_from:  # the set-point still moves at the end
            return float("nan")
        if not r[ST.any_bad]:
            return 0.0
        if r[ST.fin_bad]:
            return float("nan")
        return max(0.0, float(r[ST.last_bad] + self.dt) - self.t_from)

    def summary(self, i: int, reason: str) -> dict:
        r = self.rows[i]
        out = {
            "reason": reason,
            "settling_time_s": self.settling_time(i),
            "settling_from_s": self.t_from,
            "max_position_error_m": float(r[ST.max_pos]),
            "final_position_error_m": float(r[ST.fin_pos]),
            "max_attitude_error_deg": float(r[ST.max_att]),
            "final_attitude_error_deg": float(r[ST.fin_att]),
            "max_force_normal_N": float(r[ST.max_force]),
            "final_force_normal_N": float(r[ST.fin_force]),
            "time_saturated_s": [float(x) for x in self.sat_time[i]],
        }
        if np.isfinite(r[ST.max_bal]):
            out["energy_balance_residual_J"] = float(r[ST.max_bal])
            out["energy_balance_relative"] = float(r[ST.max_bal]) / max(1.0, float(r[ST.max_hcl]))
        return out
