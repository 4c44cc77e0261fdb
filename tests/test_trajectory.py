"""Smooth references (issue [3/6] item 2): minimum-jerk segments through keyframes.

References from outside the code under test: the minimum-jerk profile's known
shape (rest to rest over T: peak speed 15/8 Δ/T at mid-segment, position
Δ (10 s³ − 15 s⁴ + 6 s⁵) of s = t/T), the keyframes' own positions and
velocities, and central finite differences of the poses for the body twist and
of the twists for its rate.

Tolerances: the closed-form profile agrees to double round-off (observed
4e-15 m; bound 4e-14); the central differences with h = 1e-4 s have truncation
error h²/6 |⃛y| ≈ 1e-8 for these rates (observed up to 3.2e-8; bound 1e-7), with
h = 1e-6 s round-off ε/h ≈ 1e-10 (observed 7.6e-10; bound 1e-8).
"""

import numpy as np
import pytest

from phuav.lie import se3
from phuav.model.reference import Keyframe, Schedule


def _figure():
    """A yawing, rolling path with a velocity at an inner keyframe."""
    return Schedule(
        [
            Keyframe(0.0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)),
            Keyframe(2.0, (1.0, 0.5, 1.2), (5.0, -3.0, 40.0), velocity=(0.6, 0.4, 0.0),
                     rpy_rate_deg=(2.0, 0.0, 10.0)),
            Keyframe(4.5, (0.2, -0.4, 0.9), (-4.0, 2.0, 90.0)),
        ],
        "min-jerk",
    )  # fmt: skip


def test_rest_to_rest_is_the_minimum_jerk_profile():
    s = Schedule([Keyframe(1.0, (0, 0, 0)), Keyframe(3.0, (2.0, -1.0, 0.5))], "min-jerk")
    t = np.linspace(1.0, 3.0, 201)
    u = (t - 1.0) / 2.0
    shape = 10 * u**3 - 15 * u**4 + 6 * u**5
    np.testing.assert_allclose(s.position(t), shape[:, None] * [2.0, -1.0, 0.5], rtol=0, atol=4e-14)
    v = s.twists(np.array([2.0]))[0, 3:6]  # mid-segment, level: v = ṗ
    np.testing.assert_allclose(v, 15 / 8 * np.array([2.0, -1.0, 0.5]) / 2.0, rtol=0, atol=1e-13)
    # at rest before, at and after the segment
    np.testing.assert_array_equal(s.twists(np.array([0.5, 3.0, 4.0])), 0.0)


def test_the_keyframes_are_met_with_their_velocities():
    s = _figure()
    want = [[0, 0, 1.0], [1.0, 0.5, 1.2], [0.2, -0.4, 0.9]]
    np.testing.assert_allclose(s.position(np.array([0.0, 2.0, 4.5])), want, rtol=0, atol=1e-13)
    h = 1e-6  # the position's rate at the inner keyframe, from both sides
    for t in (2.0 - h, 2.0 + h):
        d = (s.position(np.array([t + h])) - s.position(np.array([t - h])))[0] / (2 * h)
        np.testing.assert_allclose(d, [0.6, 0.4, 0.0], rtol=0, atol=1e-8)


def test_the_twist_and_its_rate_are_the_derivatives_of_the_pose():
    s = _figure()
    h = 1e-4
    for t in np.linspace(0.05, 4.45, 23):
        H = s.poses(np.array([t - h, t, t + h]))
        Ht = np.linalg.inv(H[1]) @ (H[2] - H[0]) / (2 * h)  # H⁻¹ Ḣ = T̃
        w = np.array([Ht[2, 1], Ht[0, 2], Ht[1, 0]])
        tw = s.twists(np.array([t - h, t, t + h]))
        np.testing.assert_allclose(tw[1, :3], w, rtol=0, atol=1e-7)
        np.testing.assert_allclose(tw[1, 3:6], Ht[:3, 3], rtol=0, atol=1e-7)
        # the rate: (ω̇, v̇) against the difference of the twists
        np.testing.assert_allclose(tw[1, 6:], (tw[2, :6] - tw[0, :6]) / (2 * h), rtol=0, atol=1e-7)
    assert np.abs(s.twists(np.linspace(0, 4.5, 50))[:, 6:]).max() > 0.5  # it accelerates


def test_linear_segments_keep_their_rates():
    """The linear schedule's twists are unchanged: constant ṗ, ȧ; v̇ = −ω × v."""
    s = Schedule([Keyframe(0.0, (0, 0, 0)), Keyframe(2.0, (1.0, 0, 0), (0, 0, 90.0))])
    tw = s.twists(np.array([1.0]))[0]
    R = se3.rpy_to_R(0.0, 0.0, np.radians(45.0))
    np.testing.assert_allclose(tw[3:6], R.T @ [0.5, 0, 0], atol=1e-15)
    np.testing.assert_allclose(tw[:3], [0, 0, np.radians(45.0)], atol=1e-15)
    np.testing.assert_allclose(tw[9:], -np.cross(tw[:3], tw[3:6]), atol=1e-15)


@pytest.mark.parametrize(
    "kfs, interp, match",
    [
        ([Keyframe(0.0), Keyframe(1.0, (1, 0, 0), velocity=(1, 0, 0))], "min-jerk",
         "last keyframe .* must be at rest, .* drop its velocity"),
        ([Keyframe(0.0, velocity=(0, 1, 0)), Keyframe(1.0)], "min-jerk",
         "first keyframe .* must be at rest"),
        ([Keyframe(0.0), Keyframe(0.5, velocity=(1, 0, 0)), Keyframe(1.0)], "linear",
         "t = 0.5 s gives velocity: that needs interpolation = 'min-jerk'"),
        ([Keyframe(0.0), Keyframe(1.0)], "cubic", "interpolation must be one of"),
        ([Keyframe(0.0), Keyframe(0.0, (1, 0, 0))], "min-jerk", "increasing times"),
    ],
)  # fmt: skip
def test_bad_schedules_are_refused_with_one_line(kfs, interp, match):
    with pytest.raises(ValueError, match=match):
        Schedule(kfs, interp)


def test_a_scenario_can_ask_for_it():
    import warnings

    from phuav.app.schema import build, load_scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = load_scenario("free-flight", overrides=[
            "reference.interpolation=min-jerk",
            'reference.keyframes=[{t=0, position=[0,0,0]}, {t=1, position=[0.5,0,0], '
            'velocity=[0.5,0,0]}, {t=2, position=[1,0,0]}]',
        ])  # fmt: skip
        sim, _, _ = build(sc)
    assert sim.reference.interpolation == "min-jerk"
    np.testing.assert_allclose(sim.reference.twists(np.array([1.0]))[0, 3:6], [0.5, 0, 0],
                               atol=1e-13)  # fmt: skip
