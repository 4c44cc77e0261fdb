"""The Gymnasium environments (phuav.gym, phuav.bridges.gym).

Expected values from outside the environment code: Gymnasium's own checker,
scipy's rotations for the observation's attitude error, the documented reward
formula written again in numpy, the spring law f = nᵀ K_t n · depth for the
wall task, and the compiled EB-PBC run (the "residual" zero action) against
the same law sent as "wrench" actions from Python.
"""

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.spatial.transform import Rotation

import phuav.gym
from phuav.bridges.gym import hand_tuned_policy, observation_names, wrench_scale

IDS = phuav.gym.ENV_IDS
ACTIONS = ("residual", "wrench")


def _episode(env, policy, seed):
    obs, _ = env.reset(seed=seed)
    total, n = 0.0, 0
    while True:
        obs, r, term, trunc, info = env.step(policy(obs))
        total += r
        n += 1
        if term or trunc:
            return total, n, term, info


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("action", ACTIONS)
def test_gymnasium_checker_passes_without_a_warning(env_id, action):
    env = gym.make(env_id, action=action)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's advice comes as warnings
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_the_ids_are_registered_with_both_entry_points():
    for env_id in IDS:
        spec = gym.spec(env_id)
        assert spec.entry_point is not None and spec.vector_entry_point is not None
    envs = gym.make_vec("phuav/WallPush-v0", num_envs=4)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (4, envs.single_observation_space.shape[0])
    out = envs.step(envs.action_space.sample())
    assert [np.shape(x) for x in out[:4]] == [(4, obs.shape[1]), (4,), (4,), (4,)]
    envs.close()


@pytest.mark.parametrize("env_id", IDS)
def test_the_observation_is_what_the_controller_sees(env_id):
    env = gym.make(env_id).unwrapped
    obs, _ = env.reset(seed=3)
    obs, *_ = env.step(env.action_space.sample())
    s, task = env.session, env.task
    names = observation_names(task)
    assert obs.shape == (len(names),)
    H, T = s.estimate()
    H, T = H[0], T[0]
    Hc = H @ task.controller.H_B_CS
    Rd = task.setpoint[:3, :3]
    expect = np.concatenate([
        Hc[:3, 3] - task.setpoint[:3, 3], H[:3, :3].ravel(),
        Rotation.from_matrix(Rd.T @ Hc[:3, :3]).as_rotvec(), T, s.sensed_wrench[0],
        s.rotor_speeds[0] / task.vehicle.omega_max,
    ])  # fmt: skip
    if task.target_force is not None:
        assert names[-1] == "f_target"
        lo, hi = task.target_force
        assert lo <= obs[-1] <= hi
        expect = np.append(expect, obs[-1])
    np.testing.assert_allclose(obs, expect.astype(np.float32), rtol=1e-6, atol=1e-6)
    if task.target_force is not None:  # the F/T sensor is in the observation
        assert np.any(obs[21:27] != 0.0) or s.contact_force[0] == 0.0


@pytest.mark.parametrize("env_id", IDS)
def test_the_reward_is_the_documented_formula(env_id):
    env = gym.make(env_id, action="residual").unwrapped
    env.reset(seed=5)
    task = env.task
    for _ in range(60):
        _, r, term, trunc, info = env.step(env.action_space.sample() * 0.3)
        s = env.session
        Hc = s.H[0] @ task.controller.H_B_CS
        e = Hc[:3, 3] - task.setpoint[:3, 3]
        th = np.linalg.norm(Rotation.from_matrix(task.setpoint[:3, :3].T @ Hc[:3, :3]).as_rotvec())
        sat = s.saturated[0].mean()
        if task.target_force is None:
            q = 2 - np.tanh(np.linalg.norm(e) / 0.25) - np.tanh(th / 0.5)
        else:
            n = np.asarray(task.environment.wall.normal)
            et = e - (e @ n) * n
            f_t = env._b.target[0]
            q = (3 - np.tanh(abs(s.contact_force[0] - f_t) / 2) - np.tanh(np.linalg.norm(et) / 0.1)
                 - np.tanh(th / 0.5))  # fmt: skip
        np.testing.assert_allclose(r, env.dt * (q - 0.5 * sat), rtol=1e-9, atol=1e-12)
        assert info["contact_force"] == s.contact_force[0]
        assert not term and not trunc


def test_the_law_as_wrench_actions_is_the_compiled_law():
    """The EB-PBC evaluated in Python on the observation and sent as "wrench"
    actions flies the vehicle as the compiled EB-PBC does (the "residual"
    environment's zero action): the observation and the action carry the law's
    inputs and output faithfully (float32 apart)."""
    out = {}
    for action in ACTIONS:
        env = gym.make("phuav/Hover-v0", action=action)
        out[action] = _episode(env, hand_tuned_policy(env), seed=0)
        env.close()
    (r_res, n_res, *_), (r_w, n_w, *_) = out["residual"], out["wrench"]
    assert n_res == n_w == 500  # the whole 5 s episode, truncated
    np.testing.assert_allclose(r_w, r_res, rtol=1e-4)


def test_hand_tuned_beats_random_and_pushes_with_the_target_force():
    env = gym.make("phuav/WallPush-v0", action="residual")
    policy = hand_tuned_policy(env)
    env.action_space.seed(0)
    for seed in range(2):
        r_hand, n, term, info = _episode(env, policy, seed)
        assert n == 800 and not term
        f_target = env.unwrapped._b.target[0]
        # the spring asks f* of the wall: the force settles there (friction, tilt)
        assert abs(info["contact_force"] - f_target) < 0.05 * f_target
        r_rand, *_ = _episode(env, lambda o: env.action_space.sample(), seed)
        assert r_hand > r_rand + 5.0
    env.close()
    env = gym.make("phuav/Hover-v0", action="wrench")
    env.action_space.seed(1)
    r_rand, n, term, _ = _episode(env, lambda o: env.action_space.sample(), 0)
    assert term and n < 500  # random wrenches lose the vehicle
    r_hand, n, term, _ = _episode(env, hand_tuned_policy(env), 0)
    assert not term and r_hand > 5.0 > r_rand


def test_vector_env_autoresets_on_the_next_step():
    envs = gym.make_vec("phuav/Hover-v0", num_envs=6, action="wrench", episode_s=0.3)
    obs, _ = envs.reset(seed=2)
    zero = np.zeros(envs.action_space.shape, np.float32)
    hold = hand_tuned_policy(envs)
    acts = lambda o: np.where(np.arange(6)[:, None] < 3, zero, hold(o))  # noqa: E731
    ended = np.zeros(6, bool)
    for k in range(1, 31):  # 30 ticks: the episode's length
        obs, r, term, trunc, _ = envs.step(acts(obs))
        ended |= term
        assert not trunc[:3].any() or k == 30
    # vehicles 3..5 held their set-point for the whole episode: truncated at 30
    assert trunc[3:].all() and not term[3:].any()
    obs2, r2, term2, trunc2, _ = envs.step(acts(obs))
    s = envs.unwrapped.session
    assert (s.ticks[3:] == 0).all()  # restarted: their first observation, no reward
    assert (r2[3:] == 0).all() and not term2[3:].any() and not trunc2[3:].any()
    assert np.all(np.abs(obs2[3:, 0:3]) <= 0.5 + 1e-6)  # a fresh start in the box
    envs.close()


def test_a_falling_vehicle_terminates_and_comes_back():
    envs = gym.make_vec("phuav/Hover-v0", num_envs=2, action="wrench")
    obs, _ = envs.reset(seed=0)
    zero = np.zeros(envs.action_space.shape, np.float32)
    steps = 0
    while steps < 200:
        obs, r, term, trunc, info = envs.step(zero)  # no thrust: it falls
        steps += 1
        if term.all():
            break
    assert term.all() and not trunc.any() and steps < 150
    assert np.all(np.linalg.norm(obs[:, :3], axis=1) > 2.0)  # beyond max_error_m
    obs, r, term, trunc, _ = envs.step(zero)
    assert (r == 0).all() and (envs.unwrapped.session.ticks == 0).all()
    envs.close()


def test_seeded_runs_repeat_and_single_is_one_of_the_vector():
    def roll(make, seed):
        env = make()
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(9)
        rows = [obs]
        for _ in range(40):
            a = rng.uniform(-0.5, 0.5, env.action_space.shape).astype(np.float32)
            obs, r, *_ = env.step(a)
            rows.append(obs)
        env.close()
        return np.array(rows)

    vec = lambda: gym.make_vec("phuav/WallPush-v0", num_envs=1)  # noqa: E731
    one = lambda: gym.make("phuav/WallPush-v0")  # noqa: E731
    a, b = roll(vec, 7), roll(vec, 7)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, roll(vec, 8))
    np.testing.assert_array_equal(roll(one, 7), a[:, 0])


def test_wrench_scale_is_the_rotors_reach_along_each_axis():
    env = gym.make("phuav/Hover-v0").unwrapped
    v = env.task.vehicle
    scale = wrench_scale(v)
    # a linear program's answer, independently: max |e_jᵀ M λ| over the thrust box
    from scipy.optimize import linprog

    for j in range(6):
        best = 0.0
        for sign in (1, -1):
            box = list(zip(v.thrust_min, v.thrust_max))
            res = linprog(-sign * v.allocation_matrix[j], bounds=box)
            best = max(best, abs(res.fun))
        np.testing.assert_allclose(scale[j], best, rtol=1e-9)


def test_bad_arguments_are_one_clear_line():
    with pytest.raises(ValueError, match="action must be one of"):
        gym.make("phuav/Hover-v0", action="thrust")
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec("phuav/Hover-v0", num_envs=0)
    with pytest.raises(ValueError, match="episode_s"):
        gym.make("phuav/Hover-v0", episode_s=-1.0)
    with pytest.raises(ValueError, match="no wall"):
        gym.make("phuav/WallPush-v0", scenario="free-flight")


def test_without_the_extra_the_import_names_it():
    code = "import sys; sys.modules['gymnasium'] = None; import phuav.gym"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode != 0
    last = p.stderr.strip().splitlines()[-1]
    assert last == (
        "ModuleNotFoundError: the Gymnasium environments need the gym extra: "
        'pip install "phuav[gym]"'
    )
