"""The Gymnasium environments (phuav.gym, phuav.bridges.gym).

Expected values from outside the environment code: Gymnasium's own checker,
scipy's rotations for the observation's attitude error, the documented reward
formula written again in numpy, the spring law f = nᵀ K_t n · depth for the
wall task, and the compiled EB-PBC run (the "residual" zero action) against
the same law sent as "wrench" actions from Python.

Tolerances, by class: observations are float32 casts of the expected float64
numbers (two float32 ulps); rewards and the wrench scale are recomputed in
float64, to double round-off; the float32 law against the compiled one and
the task outcomes (force against f*, returns) are seeded, deterministic runs
bounded a few times above the observed deviation (or the README's returns);
box limits (start box, max_error_m) are specifications, not accuracies.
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
    # float32 casts of the same float64 numbers: ≤ 2 float32 ulps (2.4e-7 relative);
    # observed identical
    np.testing.assert_allclose(obs, expect.astype(np.float32), rtol=2.4e-7, atol=1e-12)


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
        # float64 both ways (scipy's rotation vector): round-off, observed 1.2e-15 relative
        np.testing.assert_allclose(r, env.dt * (q - 0.5 * sat), rtol=1e-14, atol=1e-17)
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
    # the law on float32 observations: deterministic, observed 2.1e-9 relative
    np.testing.assert_allclose(r_w, r_res, rtol=2e-8)


def test_hand_tuned_beats_random_and_pushes_with_the_target_force():
    env = gym.make("phuav/WallPush-v0", action="residual")
    policy = hand_tuned_policy(env)
    env.action_space.seed(0)
    for seed in range(2):
        r_hand, n, term, info = _episode(env, policy, seed)
        assert n == 800 and not term
        f_target = env.unwrapped._b.target[0]
        # the spring asks f* of the wall: the force settles there (friction, tilt);
        # seeded, observed 1.7 % and 0.9 % off
        assert abs(info["contact_force"] - f_target) < 0.05 * f_target
        r_rand, *_ = _episode(env, lambda o: env.action_space.sample(), seed)
        # README: 20.93 against 10.03; observed margins 11.3 and 9.8 (seeded)
        assert r_hand > r_rand + 5.0
    env.close()
    env = gym.make("phuav/Hover-v0", action="wrench")
    env.action_space.seed(1)
    r_rand, n, term, _ = _episode(env, lambda o: env.action_space.sample(), 0)
    assert term and n < 500  # random wrenches lose the vehicle (observed at step 73)
    r_hand, n, term, _ = _episode(env, hand_tuned_policy(env), 0)
    # README: 6.84 ± 0.46 against −0.15 ± 0.12 (of at most 10); observed 6.90 and −0.18
    assert not term and r_hand > 5.0 > r_rand


def test_vector_env_autoresets_on_the_next_step():
    """Gymnasium's NEXT_STEP: the step after an episode's end ignores that
    vehicle's action and returns its first observation with reward 0."""

    def make():
        envs = gym.make_vec("phuav/Hover-v0", num_envs=4, action="wrench", episode_s=0.3)
        return envs, envs.reset(seed=2)[0]

    (e1, o1), (e2, o2) = make(), make()
    hold1, hold2 = hand_tuned_policy(e1), hand_tuned_policy(e2)
    for k in range(1, 31):  # 30 ticks: the episode's length
        o1, r1, term, trunc, info = e1.step(hold1(o1))
        o2, *_ = e2.step(hold2(o2))
        assert not term.any()
        assert trunc.all() == (k == 30)
    assert e1.unwrapped.session.ticks.tolist() == [30] * 4
    assert set(info) >= {"contact_force", "_contact_force", "diverged", "_diverged"}
    # the reset step: two very different actions give the same first observations
    full = np.ones(e1.action_space.shape, np.float32)
    n1, r1, t1, u1, _ = e1.step(full)
    n2, r2, t2, u2, _ = e2.step(-full)
    np.testing.assert_array_equal(n1, n2)
    assert (r1 == 0).all() and not t1.any() and not u1.any()
    assert (e1.unwrapped.session.ticks == 0).all()
    # a fresh start in the box (a spec: ±0.5 m, float32 apart); observed at most 0.47 m
    assert np.all(np.abs(n1[:, 0:3]) <= 0.5 + 1e-6)
    # and the episodes go on from there: the next action counts again
    m1, *_ = e1.step(full)
    m2, *_ = e2.step(-full)
    assert not np.array_equal(m1, m2)
    e1.close()
    e2.close()


def test_a_diverged_vehicle_terminates_at_once_and_says_so():
    envs = gym.make_vec("phuav/Hover-v0", num_envs=2, action="residual")
    envs.reset(seed=0)
    s = envs.unwrapped.session
    s.restart([0], T0=np.r_[0, 0, 0, 1e200, 0, 0])  # a state the physics cannot integrate
    obs, r, term, trunc, info = envs.step(np.zeros(envs.action_space.shape, np.float32))
    assert term.tolist() == [True, False] and info["diverged"].tolist() == [True, False]
    assert r[0] == 0.0 and np.all(obs[0] == 0.0) and np.all(np.isfinite(obs))
    obs, r, term, trunc, info = envs.step(np.zeros(envs.action_space.shape, np.float32))
    assert r[0] == 0.0 and s.ticks[0] == 0 and not info["diverged"].any()  # reset, alive
    envs.close()


def test_tilting_past_the_limit_terminates():
    env = gym.make("phuav/Hover-v0", action="residual").unwrapped
    env.reset(seed=0)
    s = env.session
    from phuav.lie import se3

    s.restart([0], se3.exp(np.r_[np.radians(85.0), 0, 0, 0, 0, 0]))  # rolled 85°, at rest
    _, _, term, _, _ = env.step(np.zeros(9, np.float32))
    assert term  # 80° is the limit
    env.close()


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
    assert term.all() and not trunc.any() and steps < 150  # observed 132 (deterministic)
    assert np.all(np.linalg.norm(obs[:, :3], axis=1) > 2.0)  # beyond max_error_m (a spec)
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
        # both optima sit at a vertex of the box: a 6-term dot product's round-off,
        # ≤ 6 ulp (1.2e-15 relative); observed 1.4e-16
        np.testing.assert_allclose(scale[j], best, rtol=2e-15)


def test_bad_arguments_are_one_clear_line():
    env = gym.make("phuav/Hover-v0", action="wrench").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(6,\)"):
        env.step(np.zeros(5, np.float32))
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(np.full(6, np.nan, np.float32))
    env.close()
    task = phuav.gym.wall_push_task()
    from dataclasses import replace

    for field, value, match in [
        ("target_force", (8.0, 3.0), "target_force must be"),
        ("start_offset_m", (0.1, 0.1), "start_offset_m must be 3"),
        ("max_error_m", -1.0, "max_error_m must be a number in"),
        ("max_tilt_deg", 270.0, "max_tilt_deg must be a number in"),
        ("controller", object(), "Task.controller must be a phuav EBPBC"),
    ]:
        with pytest.raises(ValueError, match=match):
            replace(task, **{field: value})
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
        "ModuleNotFoundError: the Gymnasium environments need the gym extra "
        '(gymnasium >= 1.1): pip install "phuav[gym]"'
    )
