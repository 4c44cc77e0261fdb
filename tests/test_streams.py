"""Per-vehicle random streams (issue [4/6] item 5).

A vehicle's noise (estimate, gusts, wall sensor) depends only on the seed and
its index: not on the batch size, not on its neighbours, and a batch with one
seed per vehicle gives each vehicle, bit for bit, its run alone.  The expected
numbers of the first tick come from numpy's SeedSequence as documented in
``phuav.sim.simulator.vehicle_streams``, not from the simulator.

Tolerances: bit-for-bit equality for the runs (the claim is "bit for bit"); the
first estimate, true position plus σ_p n, to 1e-15 m, ≈ 4 ulp of its O(1) m
coordinates (observed bit-equal: it is the same sum; the bound allows the
estimator to compute it in another order).
"""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import phuav
from phuav.app.schema import build
from phuav.sim.simulator import Simulator

# every noise on: sensing (4 kinds), gusts, the wall sensor (force and torque)
NOISY = [
    "reference.keyframes=[{t = 0.0, position = [1.2, 0.0, 1.5]}]",
    "environment.wind={mean = [0.5, 0.0, 0.0], gust_std = 0.3, correlation_time = 0.5}",
    "environment.wall.sensor={noise_std = 0.05, torque_noise_std = 0.01, cutoff_hz = 0.0}",
]


def _batch(n, seed, duration=0.6):
    sc = phuav.scenario("wall-push", NOISY)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim, H0, T0 = build(sc)
    sim = Simulator(
        sim.vehicle, sim.controller, reference=sim.reference, environment=sim.environment,
        timing=sim.timing, sensing=sim.sensing, n=n, seed=seed,
    )  # fmt: skip
    return sim.run(duration, H0=H0, T0=T0), sim


def _vehicle(res, i):
    return {k: np.asarray(v)[:, i] for k, v in res.series.items() if k != "t"}


def test_a_vehicle_does_not_depend_on_the_batch_size():
    small, _ = _batch(2, seed=4)
    large, _ = _batch(5, seed=4)
    for i in range(2):
        a, b = _vehicle(small, i), _vehicle(large, i)
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"vehicle {i}, {k}")
    # and the vehicles of a batch do not share their noise
    x = large.series["ft_meas"]
    assert not np.array_equal(x[:, 0], x[:, 1])


def test_a_batch_of_seeds_is_its_runs_one_by_one():
    seeds = [7, 8, 9]
    batch, _ = _batch(3, seed=seeds)
    for i, s in enumerate(seeds):
        alone, _ = _batch(1, seed=s)
        a, b = _vehicle(batch, i), _vehicle(alone, 0)
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"seed {s}, {k}")


@pytest.mark.parametrize("n, i", [(1, 0), (3, 2)])
def test_the_first_estimate_is_the_documented_stream(n, i):
    """Position noise only: vehicle i's estimate at tick 0 is its true position
    plus σ_p times the first three normals of its estimate stream (the second
    child of SeedSequence(seed) for vehicle 0, of SeedSequence(seed,
    spawn_key=(0x7E41C1E, i)) for the others)."""
    sc = phuav.scenario("free-flight", ["sensing.position_noise=0.01"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim, H0, T0 = build(sc)
    sim = Simulator(sim.vehicle, sim.controller, reference=sim.reference,
                    sensing=sim.sensing, n=n, seed=11)  # fmt: skip
    s = sim.start(H0=H0, T0=T0)
    H_est, _ = s.estimate()
    root = np.random.SeedSequence(11)
    if i:
        root = np.random.SeedSequence(11, spawn_key=(0x7E41C1E, i))
    sense = np.random.Generator(np.random.PCG64(root.spawn(4)[1]))
    expect = H0[:3, 3] + 0.01 * sense.standard_normal(3)
    # one product and one sum: observed bit-equal; 1e-15 m ≈ 4 ulp of a 1 m coordinate
    np.testing.assert_allclose(H_est[i, :3, 3], expect, rtol=0, atol=1e-15)
    s.close()


def test_the_wall_sensor_reads_the_documented_stream():
    """Before contact the wall sensor reads its noise alone: the normal force of
    tick k is σ_f times the first of the k-th three normals of the vehicle's
    wall-sensor stream (the third child of SeedSequence(seed), documented in
    ``vehicle_stream``), the wall's normal being −x and its low-pass off.

    It also guards the compiled tick: inlining two of its parts into the loop
    (numba 0.68.1's IR inliner) once left this reading at exactly 0, a silent
    change that no energy balance sees and only this column showed."""
    sc = phuav.scenario(
        "wall-push",
        ["environment.wall.sensor={noise_std = 0.02, torque_noise_std = 0.0, cutoff_hz = 0.0}"],
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim, H0, T0 = build(sc)
    res = sim.run(0.1, H0=H0, T0=T0)  # 11 ticks; the tip is 0.5 m from the wall
    assert np.all(np.asarray(res.series["contact"])[:, 0, 0] == 0.0)  # F_n: no contact
    z = np.random.Generator(np.random.PCG64(np.random.SeedSequence(sc.seed, spawn_key=(2,))))
    want = 0.02 * z.standard_normal((11, 1, 3))[:, 0, 0]
    got = np.asarray(res.series["f_meas"])[:, 0]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-17)  # σ n, two exact sign flips
    assert np.abs(want).min() > 1e-4  # a reading of 0 cannot pass


@pytest.mark.parametrize(
    "seed, n", [(-1, 1), (True, 1), (1.5, 1), ([1, 2], 3), ("7", 1), ([1, -2], 2)]
)
def test_a_bad_seed_is_one_clear_line(seed, n):
    sc = phuav.scenario("free-flight")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim, _, _ = build(sc)
    with pytest.raises(ValueError, match=r"seed must be a whole number >= 0 or one per vehicle"):
        Simulator(sim.vehicle, sim.controller, n=n, seed=seed)


# -- the generators made many at once are numpy's own, one by one


def _same(g, h, draws=6):
    assert g.bit_generator.state == h.bit_generator.state
    assert np.array_equal(g.standard_normal(draws), h.standard_normal(draws))


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 2**130), st.integers(0, 2**40)), min_size=1, max_size=12),
    st.integers(0, 3),
)
def test_streams_made_at_once_are_numpys_seed_sequences(seeds, j):
    """The vectorised SeedSequence (``simulator._streams_of``) against numpy's
    ``SeedSequence(seed, spawn_key=...)``, seeds and indices of one and more
    32-bit words mixed in one call."""
    from phuav.sim.simulator import _streams_of, vehicle_stream

    for (s, k), g in zip(seeds, _streams_of(seeds, j), strict=True):
        _same(g, vehicle_stream(s, k, j))


def test_lazy_streams_make_each_chunk_once_and_in_place(monkeypatch):
    from phuav.sim import simulator as S

    made, real = [], S._streams_of

    def counted(seeds, j):
        made.append(len(seeds))
        return real(seeds, j)

    monkeypatch.setattr(S, "_streams_of", counted)
    seeds = S._vehicle_seeds(11, 2 * S._CHUNK + 3)
    lazy = S._LazyStreams(seeds, 1)
    last = len(seeds) - 1
    for i in (last, S._CHUNK - 1, S._CHUNK, 0):  # the last, partial chunk first
        _same(lazy[i], S.vehicle_stream(11, i, 1))
    assert lazy[-1] is lazy[last]
    assert made == [3, S._CHUNK, S._CHUNK]  # three chunks, each made once
    ref = S.vehicle_stream(11, 5, 1)
    first = lazy[5].standard_normal(4)
    assert lazy[5] is lazy[5] and np.array_equal(first, ref.standard_normal(4))
    assert np.array_equal(lazy[5].standard_normal(4), ref.standard_normal(4))  # goes on
    assert lazy[-len(seeds)] is lazy[0]
    for bad in (len(seeds), -len(seeds) - 1):
        with pytest.raises(IndexError):
            lazy[bad]
    assert made == [3, S._CHUNK, S._CHUNK]


def test_a_huge_whole_seed_is_a_seed_and_a_fraction_is_one_clear_error():
    from phuav.sim.simulator import _vehicle_seeds

    assert _vehicle_seeds(2**2000, 2) == [(2**2000, 0), (2**2000, 1)]
    assert _vehicle_seeds(np.uint64(2**63 + 1), 1) == [(2**63 + 1, 0)]
    for bad in (1.5, -1, True, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="seed must be a whole number"):
            _vehicle_seeds(bad, 1)
