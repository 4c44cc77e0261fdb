"""Gymnasium environments of phuav: ``import phuav.gym`` registers them.

===================  =========================================================
``phuav/Hover-v0``    hold the set-point from a perturbed start (the
                      free-flight scenario's betaX, gains and timing); 5 s
``phuav/WallPush-v0`` push the wall with the end-effector tip at a target
                      normal force drawn per episode in [3, 8] N (the
                      wall-push scenario: its wall, F/T sensor, sensing noise
                      and latency); 8 s
===================  =========================================================

::

    import gymnasium as gym
    import phuav.gym  # noqa: F401  (registers the environments)

    env = gym.make("phuav/Hover-v0", action="wrench")
    envs = gym.make_vec("phuav/WallPush-v0", num_envs=1000)  # one compiled call per step

Keyword arguments of both: ``action`` ("residual", the default, or
"wrench"), ``scenario`` (a built-in name or a TOML file) and ``overrides``
(as ``phuav run --set``: ``["sensing.latency=0.02"]``), ``episode_s``, and
the vector form's ``threads``.  Observations, actions, rewards and episode
ends: :mod:`phuav.bridges.gym` (and docs/model.md §10).  Needs the ``gym``
extra (``pip install "phuav[gym]"``).

This module is the application's side (it reads scenarios); the environments
themselves are :class:`phuav.bridges.gym.PhuavEnv` and
:class:`~phuav.bridges.gym.PhuavVectorEnv` of a :class:`~phuav.bridges.gym.Task`.
"""

from __future__ import annotations

import warnings

import numpy as np

from phuav.bridges.gym import PhuavEnv, PhuavVectorEnv, Task

__all__ = ["ENV_IDS", "hover_task", "wall_push_task", "register"]

#: The registered environment ids.
ENV_IDS = ("phuav/Hover-v0", "phuav/WallPush-v0")


def _pieces(scenario, overrides):
    """(vehicle, EB-PBC, environment, timing, sensing, allocation) of a scenario."""
    from phuav.app.schema import build, load_scenario

    sc = load_scenario(scenario, overrides)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a gain choice's warning: the scenario's own
        sim, _, _ = build(sc)
    ctrl = sim.controller
    from phuav.control.ebpbc import EBPBC

    if not isinstance(ctrl, EBPBC):
        raise ValueError(
            f"scenario {sc.name!r}: the Gymnasium tasks reshape an EB-PBC; its controller is "
            f"{type(ctrl).__name__} (turn the energy tank and stiffness keyframes off)"
        )
    return sc, sim, ctrl


def hover_task(scenario="free-flight", overrides=None, *, episode_s=5.0) -> Task:
    """Hold the scenario's first set-point, starting up to 0.5 m and 20°/20°/45°
    (roll, pitch, yaw) away with a small twist."""
    sc, sim, ctrl = _pieces(scenario, overrides)
    H_D = sim.reference(0.0) if callable(sim.reference) else sim.reference
    return Task(
        name="Hover", vehicle=sim.vehicles[0], controller=ctrl, setpoint=np.asarray(H_D),
        environment=sim.environment, timing=sim.timing, sensing=sim.sensing,
        allocation=sim.allocation, episode_s=episode_s,
    )  # fmt: skip


def wall_push_task(
    scenario="wall-push", overrides=None, *, episode_s=8.0, target_force=(3.0, 8.0)
) -> Task:
    """Push the scenario's wall with the tip at a target normal force.

    The set-point of the tip (the EB-PBC's centre of stiffness) is 0.5 m
    behind the wall surface at the scenario's contact point, so that the
    plain EB-PBC pushes with about K_t · 0.5 m (6 N with the paper's gains);
    the tip starts 5–15 cm in front of the wall, up to 5 cm off the contact
    point along the wall and 5° off in attitude.
    """
    sc, sim, ctrl = _pieces(scenario, overrides)
    wall = sim.environment.wall
    if wall is None:
        raise ValueError(f"scenario {sc.name!r} has no wall; WallPush needs [environment.wall]")
    n = np.asarray(wall.normal)  # out of the wall, towards the vehicle
    H_D = np.array(sim.reference(0.0) if callable(sim.reference) else sim.reference)
    # the contact point: the set-point's line onto the wall surface
    p = H_D[:3, 3]
    p_wall = p - n * float(n @ (p - np.asarray(wall.point)))
    H_D[:3, 3] = p_wall - 0.5 * n
    return Task(
        name="WallPush", vehicle=sim.vehicles[0], controller=ctrl, setpoint=H_D,
        environment=sim.environment, timing=sim.timing, sensing=sim.sensing,
        allocation=sim.allocation, episode_s=episode_s,
        start_shift=tuple(0.6 * n), start_offset_m=(0.05, 0.05, 0.05),
        start_rpy_deg=(5.0, 5.0, 5.0), start_twist=(0.05,) * 6,
        target_force=tuple(float(f) for f in target_force), max_error_m=2.0,
    )  # fmt: skip


_TASKS = {"phuav/Hover-v0": hover_task, "phuav/WallPush-v0": wall_push_task}


def _task(env_id, scenario, overrides, episode_s):
    kw = {} if episode_s is None else {"episode_s": episode_s}
    make = _TASKS[env_id]
    return make(overrides=overrides, **kw) if scenario is None else make(scenario, overrides, **kw)


def _single(env_id):
    def make(action="residual", scenario=None, overrides=None, episode_s=None, render_mode=None):
        task = _task(env_id, scenario, overrides, episode_s)
        return PhuavEnv(task, action=action, render_mode=render_mode)

    make.__name__ = f"make_{env_id.split('/')[1].split('-')[0].lower()}"
    return make


def _vector(env_id):
    def make(num_envs=1, action="residual", scenario=None, overrides=None, episode_s=None,
             threads=None, render_mode=None):  # fmt: skip
        task = _task(env_id, scenario, overrides, episode_s)
        return PhuavVectorEnv(task, num_envs, action=action, threads=threads,
                              render_mode=render_mode)  # fmt: skip

    make.__name__ = f"make_{env_id.split('/')[1].split('-')[0].lower()}_vec"
    return make


def register() -> None:
    """Register :data:`ENV_IDS` with Gymnasium (done on import; idempotent)."""
    import gymnasium as gym

    for env_id in ENV_IDS:
        if env_id in gym.registry:
            continue
        gym.register(id=env_id, entry_point=_single(env_id), vector_entry_point=_vector(env_id))


register()
