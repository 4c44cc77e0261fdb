"""RotorPy's 60 s hover step response, for the whole-process comparison in bench_all.py.

Run with the RotorPy venv's python (``benchmarks/.rotorpy-venv/bin/python``,
rotorpy==3.0.0), not phuav's: bench_all.py times this file as a subprocess, imports
included.  A minimal RotorPy simulation as in RotorPy's examples: the Hummingbird's
default parameters (the Multirotor's default), its SE3 geometric controller, and a
hover trajectory at (1, 0, 0) m from a start at rest at the origin (a 1 m step), at
RotorPy's default simulation rate of 100 Hz (one adaptive RK45 ``solve_ivp`` over each
10 ms step), no wind, default IMU and mocap, no plots, no early termination.

Prints the simulated time, RotorPy's exit status, the final position error and the
wall time of ``Environment.run`` alone.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from rotorpy.controllers.quadrotor_control import SE3Control
from rotorpy.environments import Environment
from rotorpy.trajectories.hover_traj import HoverTraj
from rotorpy.vehicles.hummingbird_params import quad_params
from rotorpy.vehicles.multirotor import Multirotor

DURATION = float(sys.argv[1]) if len(sys.argv) > 1 else 60.0
TARGET = np.array([1.0, 0.0, 0.0])  # m: the step


def main():
    hover = np.sqrt(quad_params["mass"] * 9.81 / (4 * quad_params["k_eta"]))  # rad/s
    x0 = {
        "x": np.zeros(3),
        "v": np.zeros(3),
        "q": np.array([0.0, 0.0, 0.0, 1.0]),  # [i, j, k, w]
        "w": np.zeros(3),
        "wind": np.zeros(3),
        "rotor_speeds": np.full(4, hover),
    }
    sim = Environment(
        vehicle=Multirotor(quad_params, initial_state=x0),
        controller=SE3Control(quad_params),
        trajectory=HoverTraj(x0=TARGET),
        sim_rate=100,
    )
    t0 = time.perf_counter()
    res = sim.run(t_final=DURATION, terminate=False, plot=False, animate_bool=False)
    wall = time.perf_counter() - t0
    err = np.linalg.norm(res["state"]["x"][-1] - TARGET)
    print(
        f"rotorpy: simulated {res['time'][-1]:.2f} s in {wall:.2f} s "
        f"({len(res['time']) - 1} steps), exit: {res['exit'].value}, "
        f"final position error {err * 100:.2f} cm"
    )


if __name__ == "__main__":
    main()
