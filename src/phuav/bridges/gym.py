"""Gymnasium environments on the batched compiled simulator (the ``gym`` extra).

A :class:`Task` says what a vehicle should do (hold a set-point, push a wall
with a force); :class:`PhuavVectorEnv` steps N vehicles of it in one call of
the compiled loop (a :class:`~phuav.sim.simulator.Session`: the physics,
motors, allocation, sensing and noise of a phuav run, each vehicle in its own
episode), and :class:`PhuavEnv` is one vehicle of it.  ``import phuav.gym``
registers the built-in tasks with Gymnasium ("phuav/Hover-v0",
"phuav/WallPush-v0"); ``docs/model.md`` §10 and the README section
"Gymnasium" describe them.

One environment step is one controller tick (10 ms at the scenarios' 100 Hz):
the action is held (zero-order) for the tick, the physics runs its RKMK4 steps
with motor lag, and the observation is what the controller sees at the next
tick (the scenario's sensing: noise and latency).

**Observations** (float32; vehicle frame Ψ_B, world Ψ_I z up, phuav's
conventions; "CS" is the controller's centre of stiffness: the body for
Hover, the end-effector tip for WallPush) ::

    [0:3]    e_p   CS position minus set-point position, Ψ_I (m), estimated
    [3:12]   R     attitude R^I_B, row-major, estimated
    [12:15]  e_R   attitude error log(R_Dᵀ R_CS) (rad, R_CS the CS frame's attitude),
                   estimated
    [15:21]  T     body twist (ω rad/s, v m/s), estimated
    [21:27]  W_s   sensed wrench on the vehicle (τ N m, f N), Ψ_B at the CoM
                   (zeros without a force sensor)
    [27:27+n] ω_r / ω_max, the rotors' speeds
    then the task's own entries (WallPush: the target normal force, N)

**Actions** (float32 in [−1, 1]), by ``action=``:

* ``"wrench"`` (6): the desired body wrench (τ, f) = a ⊙ ``wrench_scale``,
  Ψ_B at the CoM; ``wrench_scale`` is, per axis j, the largest |W_j| of any
  thrusts within their limits (the other components free: not a pure-axis
  reach, which is 0 for most axes of a vehicle that must also hover).  The
  allocation clips it as it clips any controller's.  No gravity compensation
  is added: the policy holds the vehicle up.
* ``"residual"`` (9): the EB-PBC of the task runs, and the action reshapes it:
  stiffness K_t (and G_t) × 4^a₀, orientational co-stiffness G_o × 4^a₁,
  damping K_d × 4^a₂, the set-point moved by δp = ``offset_m`` · a[3:6] (Ψ_I)
  and rotated by exp(``offset_rad`` · a[6:9]) (Ψ_I, applied on the left).
  Zero is the plain EB-PBC of the task.  Each change's jump of the spring's
  potential is booked in E_ref (energy the policy injects).

**Reward** per step (true state, ``dt`` the step's length, s), so that a
return is "seconds of perfect behaviour" (at most ``terms`` × the episode's
length): Hover ``dt (2 − tanh(‖e_p‖/0.25 m) − tanh(θ/0.5 rad) − ½ s)``;
WallPush ``dt (3 − tanh(|f_n − f*|/2 N) − tanh(‖e_t‖/0.1 m) − tanh(θ/0.5 rad) − ½ s)``,
with θ the attitude error angle, e_t the CS position error along the wall,
f_n the wall's normal force, f* the episode's target and s the fraction of
rotors at a thrust limit.

**Episodes** end ``terminated`` when the vehicle's state diverges, its CS is
more than ``max_error_m`` from the set-point or its z axis is more than
``max_tilt_deg`` from the vertical; ``truncated`` after ``episode_s``.  The
vector form resets a finished vehicle at its next step (Gymnasium's
``AutoresetMode.NEXT_STEP``): that step ignores its action and returns its
first observation, reward 0.  ``info`` holds, per vehicle, ``contact_force``
(N), ``saturated`` (rotors at a limit) and ``diverged``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

try:
    import gymnasium as gym
    from gymnasium import spaces
    from gymnasium.utils import seeding
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.vector.utils import batch_space
except ImportError:  # missing, or older than 1.1 (no AutoresetMode): tested in a subprocess
    raise ModuleNotFoundError(
        'the Gymnasium environments need the gym extra (gymnasium >= 1.1): pip install "phuav[gym]"'
    ) from None

from numba import njit

from phuav._jit import JIT
from phuav.control.commanded import CommandedWrench
from phuav.control.ebpbc import EBPBC, PARAMS
from phuav.lie import se3
from phuav.lie.se3 import _mul4_into, _pose_error_into, _so3_exp_into
from phuav.model.environment import Environment
from phuav.model.sensing import Sensing, Timing
from phuav.model.vehicle import Multirotor
from phuav.sim.loop import YR
from phuav.sim.simulator import Simulator

__all__ = [
    "ACTIONS",
    "PhuavEnv",
    "PhuavVectorEnv",
    "Task",
    "hand_tuned_policy",
    "observation_names",
    "wrench_scale",
]

#: The action modes (see the module docstring).
ACTIONS = ("wrench", "residual")


@dataclass(frozen=True)
class Task:
    """What the vehicles of an environment do (see the module docstring).

    vehicle, controller, environment, timing, sensing, allocation : as for
    :class:`~phuav.sim.simulator.Simulator`; ``controller`` is the task's
    EB-PBC (the law the ``"residual"`` actions reshape; its centre of
    stiffness is the point the task is about).
    setpoint : (4, 4) the desired pose of the centre of stiffness, H^I_D.
    start_offset_m, start_rpy_deg, start_twist : the initial state is the
        set-point's pose shifted by a uniform draw in ±``start_offset_m`` (Ψ_I,
        per axis), rotated by roll/pitch/yaw uniform in ±``start_rpy_deg``,
        with a body twist uniform in ±``start_twist`` (ω rad/s, v m/s).
    start_shift : (3,) m, a fixed shift of the initial CS position from the
        set-point (WallPush: start in front of the wall).
    target_force : (lo, hi) N, a target normal force drawn per episode (a
        wall task), or None.
    """

    name: str
    vehicle: Multirotor
    controller: EBPBC
    setpoint: np.ndarray
    environment: Environment = field(default_factory=Environment)
    timing: Timing = field(default_factory=Timing)
    sensing: Sensing = field(default_factory=Sensing)
    allocation: str = "clip"
    episode_s: float = 5.0
    start_offset_m: tuple = (0.5, 0.5, 0.5)
    start_rpy_deg: tuple = (20.0, 20.0, 45.0)
    start_twist: tuple = (0.2, 0.2, 0.2, 0.2, 0.2, 0.2)
    start_shift: tuple = (0.0, 0.0, 0.0)
    target_force: tuple | None = None
    max_error_m: float = 2.0
    max_tilt_deg: float = 80.0
    offset_m: float = 0.25
    offset_rad: float = 0.3

    def __post_init__(self):
        object.__setattr__(self, "setpoint", se3.check_pose(self.setpoint, "setpoint").copy())
        if not isinstance(self.controller, EBPBC):
            raise ValueError(
                "Task.controller must be a phuav EBPBC (the law the residual actions reshape, "
                "whose centre of stiffness the task is about); got "
                f"{type(self.controller).__name__}"
            )
        if not isinstance(self.vehicle, Multirotor):
            raise ValueError(f"Task.vehicle must be a phuav Multirotor; got {self.vehicle!r}")
        for name, lo, hi in (("episode_s", 0.0, np.inf), ("max_error_m", 0.0, np.inf),
                             ("max_tilt_deg", 0.0, 180.0), ("offset_m", 0.0, 10.0),
                             ("offset_rad", 0.0, np.pi)):  # fmt: skip
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating)) and not isinstance(v, bool)
                    and np.isfinite(v) and lo < v <= hi):  # fmt: skip
                raise ValueError(f"{name} must be a number in ({lo:g}, {hi:g}]; got {v!r}")
        for name, size in (("start_offset_m", 3), ("start_rpy_deg", 3), ("start_twist", 6),
                           ("start_shift", 3)):  # fmt: skip
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (size,) or not np.all(np.isfinite(v)):
                raise ValueError(
                    f"{name} must be {size} finite numbers; got {getattr(self, name)!r}"
                )
            if name != "start_shift" and np.any(v < 0):
                raise ValueError(f"{name} must be >= 0 (a half-width); got {getattr(self, name)!r}")
        if self.target_force is not None:
            if self.environment.wall is None:
                raise ValueError("target_force needs a wall in the environment (a contact task)")
            f = np.asarray(self.target_force, dtype=np.float64)
            if f.shape != (2,) or not np.all(np.isfinite(f)) or not (0 <= f[0] <= f[1]):
                raise ValueError(
                    "target_force must be (lo, hi) in N with 0 <= lo <= hi; "
                    f"got {self.target_force!r}"
                )


def observation_names(task: Task) -> list[str]:
    """The names of the observation's entries, in order."""
    n = task.vehicle.n_rotors
    names = [f"e_p_{a}" for a in "xyz"] + [f"R_{i}{j}" for i in range(3) for j in range(3)]
    names += [f"e_R_{a}" for a in "xyz"] + ["wx", "wy", "wz", "vx", "vy", "vz"]
    names += ["tau_s_x", "tau_s_y", "tau_s_z", "f_s_x", "f_s_y", "f_s_z"]
    names += [f"omega_{r + 1}" for r in range(n)]
    if task.target_force is not None:
        names.append("f_target")
    return names


def wrench_scale(vehicle: Multirotor) -> np.ndarray:
    """(6,) per axis j, the largest |W_j| = |(M λ)_j| over thrusts λ within their
    limits, the other components of M λ free."""
    M = vehicle.allocation_matrix
    lo, hi = vehicle.thrust_min, vehicle.thrust_max
    top = np.sum(np.maximum(M * lo, M * hi), axis=1)
    bottom = np.sum(np.minimum(M * lo, M * hi), axis=1)
    return np.maximum(np.abs(top), np.abs(bottom))


# ------------------------------------------------------------ compiled parts
# The per-step work of N vehicles in three compiled calls (observations,
# scores, residual actions): in numpy it took longer than the physics.


@njit(**JIT)
def _observe_kernel(inp, wr, geo, target, lim, out):
    """Observations (module docstring) of every vehicle into ``out`` (N, n_obs),
    clipped to ±``lim``; ``geo`` = (H_B_CS, H_D, omega_max, diverged): a
    diverged vehicle's row is zeros."""
    H_B_CS, H_D, omega_max, diverged = geo
    N, n_obs = out.shape
    n = wr.shape[1]
    Hc = np.empty((4, 4))
    e = np.empty(3)
    w = np.empty(3)
    for i in range(N):
        rec = inp[i, 0]
        row = out[i]
        if diverged[i]:
            row[:] = 0.0
            continue
        _mul4_into(rec.H, H_B_CS, Hc)
        _pose_error_into(Hc, H_D, e, w)
        for a in range(3):
            row[a] = e[a]
            row[12 + a] = w[a]
            for b in range(3):
                row[3 + 3 * a + b] = rec.H[a, b]
        for a in range(6):
            row[15 + a] = rec.T[a]
            row[21 + a] = rec.W_s[a]
        for r in range(n):
            row[27 + r] = wr[i, r] / omega_max[r]
        if n_obs > 27 + n:
            row[27 + n] = target[i]
        for j in range(n_obs):
            v = row[j]
            if v != v:
                v = 0.0
            row[j] = min(max(v, -lim[j]), lim[j])


@njit(**JIT)
def _score_kernel(bt_parts, geo, target, cfg, r, term, trunc):
    """Rewards ``r``, terminations and truncations of every vehicle's true state.

    bt_parts = (H, contact normal force, Yr, ticks, diverged); geo = (H_B_CS, H_D,
    wall normal); cfg = (dt, max_error_m, cos(max_tilt), max_ticks, has_target,
    YR.sat_lo, YR.sat_hi).  A diverged vehicle (or a non-finite pose) is
    terminated with reward 0."""
    H, F_n, Yr, ticks, diverged = bt_parts
    H_B_CS, H_D, n_w = geo
    dt, max_err, cos_tilt, max_ticks = cfg[0], cfg[1], cfg[2], cfg[3]
    has_target = cfg[4] > 0.5
    lo, hi = int(cfg[5]), int(cfg[6])
    n = Yr.shape[2]
    Hc = np.empty((4, 4))
    w = np.empty(3)
    e = np.empty(3)
    for i in range(H.shape[0]):
        ok = not diverged[i]
        for a in range(4):
            for b in range(4):
                ok = ok and np.isfinite(H[i, a, b])
        if not ok:
            r[i] = 0.0
            term[i] = True
            trunc[i] = False
            continue
        _mul4_into(H[i], H_B_CS, Hc)
        _pose_error_into(Hc, H_D, e, w)
        theta = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        dist = np.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        sat = 0.0
        for j in range(n):
            if Yr[i, lo, j] > 0.5 or Yr[i, hi, j] > 0.5:
                sat += 1.0
        sat /= n
        if has_target:
            en = e[0] * n_w[0] + e[1] * n_w[1] + e[2] * n_w[2]
            et = 0.0
            for a in range(3):
                d = e[a] - en * n_w[a]
                et += d * d
            q = (3.0 - np.tanh(abs(F_n[i] - target[i]) / 2.0) - np.tanh(np.sqrt(et) / 0.1)
                 - np.tanh(theta / 0.5))  # fmt: skip
        else:
            q = 2.0 - np.tanh(dist / 0.25) - np.tanh(theta / 0.5)
        r[i] = dt * (q - 0.5 * sat)
        term[i] = dist > max_err or H[i, 2, 2] < cos_tilt
        trunc[i] = (not term[i]) and ticks[i] >= max_ticks


@njit(**JIT)
def _residual_kernel(a, base, gains, H_D, offs, P_out, H_out):
    """The EB-PBC parameters and set-points of residual actions ``a`` (N, 9):
    ``gains`` rows (start, stop, action index) scale p[start:stop] by 4^a[k];
    ``offs`` = (offset_m, offset_rad)."""
    R = np.empty((3, 3))
    u = np.empty(3)
    for i in range(a.shape[0]):
        for j in range(base.shape[0]):
            P_out[i, j] = base[j]
        for g in range(gains.shape[0]):
            k = 4.0 ** min(max(a[i, gains[g, 2]], -1.0), 1.0)
            for j in range(gains[g, 0], gains[g, 1]):
                P_out[i, j] *= k
        for c in range(3):
            u[c] = offs[1] * min(max(a[i, 6 + c], -1.0), 1.0)
        _so3_exp_into(u, R)
        for x in range(3):
            H_out[i, x, 3] = H_D[x, 3] + offs[0] * min(max(a[i, 3 + x], -1.0), 1.0)
            for y in range(3):
                H_out[i, x, y] = R[x, 0] * H_D[0, y] + R[x, 1] * H_D[1, y] + R[x, 2] * H_D[2, y]
            H_out[i, 3, x] = 0.0
        H_out[i, 3, 3] = 1.0


#: Observation bounds (the Box): far beyond any state an episode keeps.
_OBS_LIMITS = {"e_p": 10.0, "R": 1.0, "e_R": np.pi, "omega": 50.0, "v": 20.0,
               "tau": 100.0, "f": 1000.0, "rotor": 1.5, "target": 100.0}  # fmt: skip


def _limits(task: Task) -> tuple[np.ndarray, np.ndarray]:
    L = _OBS_LIMITS
    n = task.vehicle.n_rotors
    hi = [L["e_p"]] * 3 + [L["R"]] * 9 + [L["e_R"]] * 3 + [L["omega"]] * 3 + [L["v"]] * 3
    hi += [L["tau"]] * 3 + [L["f"]] * 3 + [L["rotor"]] * n
    if task.target_force is not None:
        hi.append(L["target"])
    hi = np.asarray(hi, dtype=np.float64)
    lo = -hi
    lo[27 : 27 + n] = 0.0
    return lo, hi


class _Batch:
    """The task's logic on a Session of N vehicles: starts, actions,
    observations, rewards, ends (one implementation for both env forms)."""

    def __init__(self, task: Task, n: int, action: str, threads: int | None):
        if action not in ACTIONS:
            raise ValueError(f"action must be one of {ACTIONS}; got {action!r}")
        self.task, self.N, self.action = task, int(n), action
        self.threads = threads
        self.dt = task.timing.control_dt
        self.max_ticks = int(round(task.episode_s / self.dt))
        if self.max_ticks < 1:
            raise ValueError("episode_s is shorter than one controller tick; lengthen it")
        self.H_B_CS = np.ascontiguousarray(task.controller.H_B_CS)
        self.H_CS_B = se3.inv(self.H_B_CS)
        self.base = task.controller.compiled().params.copy()
        self.gains = np.array(
            [[PARAMS.slice(k).start, PARAMS.slice(k).stop, j]
             for k, j in (("K_t", 0), ("G_t", 0), ("G_o", 1), ("K_d", 2))], dtype=np.int64,
        )  # fmt: skip
        self.scale = wrench_scale(task.vehicle)
        self.omega_max = np.ascontiguousarray(task.vehicle.omega_max, dtype=np.float64)
        self.lo, self.hi = _limits(task)
        self.lim = np.maximum(np.abs(self.lo), self.hi)
        self.n_obs = self.lo.size
        self.n_act = 6 if action == "wrench" else 9
        self.session = None
        self.target = np.zeros(self.N)
        wall = task.environment.wall
        self.wall_n = np.zeros(3) if wall is None else np.asarray(wall.normal, dtype=np.float64)
        self.cfg = np.array([
            self.dt, task.max_error_m, np.cos(np.radians(task.max_tilt_deg)), self.max_ticks,
            task.target_force is not None, YR.sat_lo, YR.sat_hi,
        ])  # fmt: skip
        self.obs = np.zeros((self.N, self.n_obs))
        self.r = np.zeros(self.N)
        self.term = np.zeros(self.N, dtype=np.bool_)
        self.trunc = np.zeros(self.N, dtype=np.bool_)
        self.P = np.zeros((self.N, self.base.size))
        self.Hs = np.zeros((self.N, 4, 4))

    # ------------------------------------------------------------ starts
    def open(self, rng: np.random.Generator):
        """A new session (its noise seeded from ``rng``), every vehicle started."""
        if self.session is not None:
            self.session.close()
        t = self.task
        ctrl = CommandedWrench() if self.action == "wrench" else t.controller
        sim = Simulator(
            t.vehicle, ctrl, reference=t.setpoint, environment=t.environment, timing=t.timing,
            sensing=t.sensing, allocation=t.allocation, n=self.N, gravity=t.controller.g,
            seed=int(rng.integers(2**31)),
        )  # fmt: skip
        H0, T0, f = self._draw(rng, self.N)
        self.target[:] = f
        self.session = sim.start(H0=H0, T0=T0, threads=self.threads)

    def restart(self, idx, rng: np.random.Generator):
        H0, T0, f = self._draw(rng, idx.size)
        self.target[idx] = f
        self.session.restart(idx, H0, T0)

    def _draw(self, rng, m):
        """m initial states: CS pose around the set-point, body pose from it."""
        t = self.task
        off = rng.uniform(-1, 1, (m, 3)) * np.asarray(t.start_offset_m)
        rpy = np.deg2rad(rng.uniform(-1, 1, (m, 3)) * np.asarray(t.start_rpy_deg))
        tw = rng.uniform(-1, 1, (m, 6)) * np.asarray(t.start_twist)
        f = rng.uniform(*t.target_force, m) if t.target_force is not None else np.zeros(m)
        R = se3.rpy_to_R(rpy[:, 0], rpy[:, 1], rpy[:, 2])
        H_cs = np.broadcast_to(np.eye(4), (m, 4, 4)).copy()
        H_cs[:, :3, :3] = t.setpoint[:3, :3] @ R
        H_cs[:, :3, 3] = t.setpoint[:3, 3] + np.asarray(t.start_shift) + off
        return H_cs @ self.H_CS_B, tw, f

    # ------------------------------------------------------------ actions
    def act(self, a, idx=None):
        """Apply actions ``a`` (N or len(idx), n_act) to vehicles ``idx`` (default all)."""
        m = self.N if idx is None else idx.size
        a = np.asarray(a, dtype=np.float64)
        if a.size != m * self.n_act:
            one = f"({self.n_act},)" if self.N == 1 else f"({self.N}, {self.n_act})"
            raise ValueError(
                f"action must have shape {one} ({self.action} actions); got shape {a.shape}"
            )
        a = a.reshape(m, self.n_act)
        if not np.all(np.isfinite(a)):
            raise ValueError("action must be finite; got NaN or inf (actions are in [-1, 1])")
        s = self.session
        if self.action == "wrench":
            s.set_params(np.clip(a, -1.0, 1.0) * self.scale, idx)
            return
        P, Hs = (self.P, self.Hs) if idx is None else (self.P[:m], self.Hs[:m])
        t = self.task
        offs = np.array([t.offset_m, t.offset_rad])
        _residual_kernel(a, self.base, self.gains, t.setpoint, offs, P, Hs)
        s.set_params(P, idx)
        s.set_reference(Hs, idx, check=False)

    # ------------------------------------------------------------ reading
    def observe(self) -> np.ndarray:
        bt = self.session.batch
        geo = (self.H_B_CS, self.task.setpoint, self.omega_max, self.session.diverged)
        _observe_kernel(bt.inp, bt.wr, geo, self.target, self.lim, self.obs)
        return self.obs.astype(np.float32)

    def score(self):
        """Rewards, terminations, truncations and info of the vehicles' true state."""
        s = self.session
        bt = s.batch
        diverged = s.diverged
        f_n = s.contact_force
        parts = (bt.H, f_n, bt.Yr, s.ticks, diverged)
        geo = (self.H_B_CS, self.task.setpoint, self.wall_n)
        _score_kernel(parts, geo, self.target, self.cfg, self.r, self.term, self.trunc)
        info = {"contact_force": f_n, "saturated": s.saturated.sum(axis=1), "diverged": diverged}
        return self.r.copy(), self.term.copy(), self.trunc.copy(), info

    def vector_info(self, info: dict) -> dict:
        """``info`` in Gymnasium's vector convention: each key with its ``_key``
        mask (here every environment has every key)."""
        out = dict(info)
        for k in info:
            out["_" + k] = np.ones(self.N, dtype=bool)
        return out

    def close(self):
        if self.session is not None:
            self.session.close()
            self.session = None


def _spaces(b: _Batch):
    obs = spaces.Box(b.lo.astype(np.float32), b.hi.astype(np.float32), dtype=np.float32)
    act = spaces.Box(-1.0, 1.0, (b.n_act,), dtype=np.float32)
    return obs, act


class PhuavVectorEnv(VectorEnv):
    """``num_envs`` vehicles of a :class:`Task`, stepped in one compiled call.

    ``action``: "wrench" or "residual" (module docstring); ``threads``: the
    compiled loop's threads (default numba's).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, task: Task, num_envs: int = 1, *, action: str = "residual",
                 threads: int | None = None, render_mode=None):  # fmt: skip
        if isinstance(num_envs, bool) or int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a whole number >= 1; got {num_envs!r}")
        self.task = task
        self.num_envs = int(num_envs)
        self._b = _Batch(task, self.num_envs, action, threads)
        self.single_observation_space, self.single_action_space = _spaces(self._b)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = render_mode
        self.wrench_scale = self._b.scale
        self.setpoint = task.setpoint
        self.dt = self._b.dt
        self._finished = np.zeros(self.num_envs, dtype=bool)
        self._all = np.arange(self.num_envs)

    @property
    def session(self):
        """The :class:`~phuav.sim.simulator.Session` behind the environments."""
        return self._b.session

    def reset(self, *, seed=None, options=None):
        if seed is not None or self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        self._b.open(self.np_random)
        self._finished[:] = False
        return self._b.observe(), {}

    def step(self, actions):
        if self._b.session is None:
            raise RuntimeError("call reset() before step()")
        b = self._b
        if self._finished.any():
            live = np.flatnonzero(~self._finished)
            b.act(np.asarray(actions)[live], live)
        else:
            b.act(actions)
        b.session.step()
        done = np.flatnonzero(self._finished)
        if done.size:
            b.restart(done, self.np_random)
        obs = b.observe()
        r, term, trunc, info = b.score()
        r[done], term[done], trunc[done] = 0.0, False, False
        self._finished = term | trunc
        return obs, r, term, trunc, b.vector_info(info)

    def close_extras(self, **kwargs):
        self._b.close()


class PhuavEnv(gym.Env):
    """One vehicle of a :class:`Task` (the vector form's machinery with N = 1)."""

    metadata = {"render_modes": []}

    def __init__(self, task: Task, *, action: str = "residual", render_mode=None):
        self.task = task
        self._b = _Batch(task, 1, action, threads=1)
        self.observation_space, self.action_space = _spaces(self._b)
        self.render_mode = render_mode
        self.wrench_scale = self._b.scale
        self.setpoint = task.setpoint
        self.dt = self._b.dt

    @property
    def session(self):
        return self._b.session

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._b.open(self.np_random)
        return self._b.observe()[0], {}

    def step(self, action):
        if self._b.session is None:
            raise RuntimeError("call reset() before step()")
        self._b.act(np.asarray(action)[None])
        self._b.session.step()
        obs = self._b.observe()[0]
        r, term, trunc, info = self._b.score()
        return obs, float(r[0]), bool(term[0]), bool(trunc[0]), {k: v[0] for k, v in info.items()}

    def close(self):
        self._b.close()


def hand_tuned_policy(env):
    """The task's EB-PBC as a policy, ``obs (…, n_obs) -> action``: the
    baseline a learnt policy is compared with.

    ``"wrench"`` actions: the law W of the task's EB-PBC (paper (36)–(40)) on
    the observed pose and twist, divided by ``wrench_scale``.  ``"residual"``:
    zero (the law itself), and on a contact task the set-point offset that asks
    the spring for the target force: depth ``f* / (nᵀ K_t n)`` behind the wall.
    """
    b = env.unwrapped._b
    t = b.task
    ctrl = t.controller
    n = t.vehicle.n_rotors
    H_D = t.setpoint
    if b.action == "residual" and t.target_force is not None:
        wall = t.environment.wall
        nw = np.asarray(wall.normal)
        k_n = float(nw @ ctrl.K_t @ nw)
        depth0 = float(nw @ (np.asarray(wall.point) - H_D[:3, 3]))  # set-point depth, m

    def policy(obs):
        obs = np.asarray(obs, dtype=np.float64)
        one = obs.ndim == 1
        o = obs[None] if one else obs
        if b.action == "wrench":
            H_cs = np.broadcast_to(np.eye(4), (len(o), 4, 4)).copy()
            H_cs[:, :3, :3] = o[:, 3:12].reshape(-1, 3, 3) @ b.H_B_CS[:3, :3]
            H_cs[:, :3, 3] = o[:, 0:3] + H_D[:3, 3]
            H = H_cs @ b.H_CS_B  # the body's pose
            a = ctrl.wrench(H, o[:, 15:21], H_D) / b.scale
        else:
            a = np.zeros((len(o), 9))
            if t.target_force is not None:
                f = o[:, 27 + n]
                a[:, 3:6] = np.outer(-(f / k_n - depth0) / t.offset_m, nw)
        a = np.clip(a, -1.0, 1.0).astype(np.float32)
        return a[0] if one else a

    return policy
