"""Bad input gets one line naming the field and the fix ([4/6] item 1, a first
corpus): each case is a scenario override of a built-in and the fragment its
message must hold; none may run, and none may give a traceback at the CLI.

Tolerances: almost every check here is on a message; the one numerical check
(so3_log on a proper rotation) is to double round-off."""

from __future__ import annotations

import numpy as np
import pytest

import phuav
from phuav.app.schema import ScenarioError, build, load_scenario
from test_cli import cli

#: (override, expected fragment of the message)
CASES = [
    ("duration=true", "duration: True is a boolean, not a number"),
    ("duration=0.001", "shorter than one controller tick"),
    ("duration=nan", "duration is NaN (not a number)"),
    ("duration=inf", "duration is inf: give a finite number"),
    ("duration=1e12", "less than or equal to 1000000"),
    ("duration=-5", "greater than 0"),
    ("seed=1.5", "seed"),
    ("seed=-1", "greater than or equal to 0"),
    ("ideal=1", "ideal: Input should be a valid boolean"),
    ("vehicle.mass=0", "vehicle.mass: Input should be greater than 0"),
    ("vehicle.mass=inf", "vehicle.mass is inf"),
    ("vehicle.mass=nan", "vehicle.mass is NaN"),
    ("vehicle.tau_m=inf", "vehicle.tau_m is inf"),
    ("vehicle.tau_m=100", "vehicle.tau_m: Input should be less than or equal to 10"),
    ("vehicle.alpha_deg=95", "vehicle.alpha_deg: Input should be less than 90"),
    ("vehicle.k_f=-1", "vehicle.k_f: Input should be greater than 0"),
    ("vehicle.omega_max=1e9", "vehicle.omega_max: Input should be less than or equal to"),
    ("vehicle.J=[1,2]", "J must have 3 (diagonal) or 9"),
    ("vehicle.J=[nan,0.05,0.09]", "vehicle.J.0 is NaN"),
    ("vehicle.com_offset=[1e6,0,0]", "outside the arms (L = 0.34 m)"),
    ("vehicle.com_offset=[0,0]", "vehicle.com_offset"),
    ("vehicle.allocation='best'", "vehicle.allocation"),
    ("vehicle.colour='red'", "unknown key 'colour' in vehicle"),
    ("controller.K_t=[1e300,12,12]", "beyond the stated bound 1e+06"),
    ("controller.K_t=[nan,12,12]", "controller.K_t.0 is NaN"),
    ("controller.K_t=[-1,12,12]", "controller.K_t"),
    ("controller.K_d=[1,2,3]", "controller.K_d"),
    ("controller.K_o=[true,0.8,0.5]", "is a boolean, not a number"),
    ("controller.mass=0", "controller.mass: Input should be greater than 0"),
    ("controller.tank.min=20", "min <= initial <= max"),
    ("controller.Kt=[1,1,1]", "did you mean 'K_t'"),
    ("sensing.latency=100", "sensing.latency: Input should be less than or equal to 1"),
    ("sensing.latency=1e9", "sensing.latency: Input should be less than or equal to 1"),
    ("sensing.latency=-0.01", "greater than or equal to 0"),
    ("sensing.position_noise=nan", "sensing.position_noise is NaN"),
    ("timing.physics_dt=0.5", "timing.physics_dt: Input should be less than or equal to 0.1"),
    ("timing.physics_dt=0.05", "longer than the controller's period"),
    ("timing.control_rate=0", "timing.control_rate: Input should be greater than 0"),
    ("environment.wall.stiffness=inf", "environment.wall.stiffness is inf"),
    ("environment.wall.stiffness=1e12", "less than or equal to 1000000000"),
    ("environment.wall.sensor.bias=nan", "environment.wall.sensor.bias is NaN"),
    ("environment.wall.friction=-0.1", "greater than or equal to 0"),
    ("environment.wall.until=0", "environment.wall.until: Input should be greater than 0"),
    ("reference.interpolation='cubic'", "reference.interpolation"),
]


@pytest.mark.parametrize(("override", "fragment"), CASES, ids=[c[0] for c in CASES])
def test_a_bad_override_is_refused_with_its_field(override, fragment):
    with pytest.raises(ScenarioError) as e:
        load_scenario("wall-push", [override])
    msg = str(e.value)
    assert fragment in msg, msg
    assert "\n" not in msg  # one line


KEYFRAMES = [
    ("[{t=0.0, position=[0,0,1]}, {t=0.0, position=[1,0,1]}]", "keyframes[1].t = 0 s is not after"),
    ("[{t=5.0, position=[0,0,1]}, {t=2.0, position=[1,0,1]}]", "keyframe times must strictly"),
]  # fmt: skip


@pytest.mark.parametrize(("frames", "fragment"), KEYFRAMES)
def test_keyframes_out_of_order_are_refused_not_sorted(frames, fragment):
    with pytest.raises(ScenarioError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        load_scenario("free-flight", [f"reference.keyframes={frames}"])


def test_latency_longer_than_the_run():
    with pytest.raises(ScenarioError, match="is not shorter than the run"):
        load_scenario("free-flight", ["sensing.latency=0.5", "duration=0.3"])
    sim, H0, _ = build(load_scenario("free-flight", ["sensing.latency=0.5"]))
    with pytest.raises(ValueError, match="is not shorter than the run"):
        sim.run(0.3, H0=H0)
    with pytest.raises(ValueError, match="beyond the stated bound 1 s"):
        phuav.Sensing(latency=100.0)


def test_an_inertia_no_rigid_body_has():
    """J = diag(0.01, 0.01, 0.1): 0.01 + 0.01 < 0.1, positive definite but impossible."""
    with pytest.raises(ValueError, match="triangle inequality"):
        phuav.Hexarotor.betax(J=np.diag([0.01, 0.01, 0.1]))
    with pytest.raises(ValueError, match="triangle inequality"):
        phuav.simulate(phuav.scenario("free-flight", ["vehicle.J=[0.01,0.01,0.1]"]))


def test_too_short_a_run_through_the_api():
    with pytest.raises(ValueError, match="shorter than one controller tick"):
        build(load_scenario("free-flight"))[0].run(0.001)


@pytest.mark.parametrize(
    "override", ["duration=true", "sensing.latency=1e9", "vehicle.tau_m=inf", "duration=1e12"]
)
def test_the_cli_says_one_line_and_no_traceback(override, tmp_path):
    r = cli("run", "wall-push", "--set", override, "--no-plots", "--out", "o", cwd=tmp_path)
    assert r.returncode == 2
    lines = [x for x in r.stderr.splitlines() if x.startswith("phuav: error:")]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()  # refused before anything was written


def _octorotor():
    """Eight tilted rotors (as examples/tilted_octorotor.py)."""
    from phuav import se3

    rotors = []
    for k in range(8):
        Rz = se3.rot_z(k * np.pi / 4.0)
        axis = Rz @ se3.rot_x((-1) ** k * np.radians(35.0)) @ np.array([0.0, 0.0, 1.0])
        rotors.append(phuav.Rotor(position=tuple(Rz @ np.array([0.4, 0.0, 0.0])),
                                  axis=tuple(axis), spin=(-1) ** (k + 1)))  # fmt: skip
    return phuav.Multirotor(tuple(rotors), mass=2.4, J=np.diag([0.08, 0.08, 0.15]))


def test_rotor_counts_that_do_not_match_are_refused_before_the_compiled_code():
    """An eight-rotor allocation model on the six-rotor betaX once corrupted the
    heap (the loop sized its arrays by the vehicle); six on eight gave garbage."""
    sim, H0, _ = build(load_scenario("free-flight"))
    hexa, octo = phuav.Hexarotor.betax(), _octorotor()
    with pytest.raises(ValueError, match="allocation_model has 8 rotors, vehicle 0 has 6"):
        phuav.Simulator(hexa, sim.controller, allocation_model=octo)
    with pytest.raises(ValueError, match="allocation_model has 6 rotors, vehicle 0 has 8"):
        phuav.Simulator(octo, sim.controller, allocation_model=hexa)
    with pytest.raises(ValueError, match="vehicle 1 has 8 rotors"):
        phuav.Simulator([hexa, octo], sim.controller)


@pytest.mark.parametrize("n", [0, -3, 2.5, True])
def test_a_batch_size_below_one_is_refused(n):
    sim, _, _ = build(load_scenario("free-flight"))
    with pytest.raises(ValueError, match="n \\(the batch size\\) must be a whole number >= 1"):
        phuav.Simulator(phuav.Hexarotor.betax(), sim.controller, n=n)


def test_the_public_se3_maps_refuse_a_matrix_off_so3():
    from phuav import se3

    with pytest.raises(ValueError, match=r"R is not a rotation: ‖RᵀR − I‖_F = 5.2"):
        se3.so3_log(2.0 * np.eye(3))  # ‖4I − I‖_F = 3√3 = 5.196
    with pytest.raises(ValueError, match="a reflection"):
        se3.so3_log(np.diag([1.0, 1.0, -1.0]))
    H = np.eye(4)
    H[:3, :3] *= 1.01
    for fn in (se3.log, se3.inv, se3.Ad):
        with pytest.raises(ValueError, match="not on SO\\(3\\)"):
            fn(H)
    # on SO(3): fine, to round-off (observed exact)
    np.testing.assert_allclose(se3.so3_log(se3.rot_z(0.3)), [0.0, 0.0, 0.3], rtol=1e-15, atol=0)


@pytest.mark.parametrize(
    ("vary", "fragment"),
    [
        ("timing.control_rate=choice:100.0,300.0", "the value 300.0 gives an invalid scenario"),
        ("vehicle.J=scale:-1:1", "the factor -1.0 gives an invalid scenario: J must be positive"),
    ],
)
def test_a_sweep_checks_every_edge_by_building_it(vary, fragment, tmp_path):
    """Both passed the up-front check (schema only) and then failed run by run."""
    r = cli("sweep", "free-flight", "--n", "4", "--vary", vary, "--set", "duration=1",
            "--out", str(tmp_path / "s"), "--no-plot")  # fmt: skip
    assert r.returncode == 2 and fragment in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "s" / "results.parquet").exists()


def test_a_log_too_large_for_the_machine_is_one_line_at_the_cli(tmp_path):
    r = cli("run", "free-flight", "--duration", "900000", "--no-plots", "--out", "o", cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "record='summary'" in r.stderr and "phuav: error: record='full' would log" in r.stderr


def test_a_binary_or_absurdly_nested_file_is_one_line_naming_it(tmp_path):
    binary = tmp_path / "bin.toml"
    binary.write_bytes(bytes(range(128, 256)))
    with pytest.raises(ScenarioError, match=r"bin.toml: not a text file \(byte 0 is not UTF-8\)"):
        load_scenario(binary)
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ScenarioError, match="deep.toml: nested too deeply"):
        load_scenario(deep)
    r = cli("run", str(deep), "--no-plots")
    assert r.returncode == 2 and "Traceback" not in r.stderr and "RecursionError" not in r.stderr
