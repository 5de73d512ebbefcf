"""``python -m ffrepro.bench``: throughput of the simulation core, one ``name: value`` per line.

Figures are measured on the shipped 100 x 100 lake, one thread, after a warm-up call (Numba's
compilation is not timed).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import ffrepro
from ffrepro.envs.lake import transition_tables
from ffrepro.envs.maps import holes_of, load_map
from ffrepro.kernels.lake import random_walk
from ffrepro.kernels.rng import seed_lanes


def _timed(fn, *args) -> float:
    start = time.perf_counter()
    fn(*args)
    return time.perf_counter() - start


def bench_env(lanes: int, steps: int, gym_steps: int) -> dict[str, float]:
    desc = load_map("lake100")
    holes = holes_of(desc)
    tables = transition_tables(holes, (holes.shape[0] - 1, holes.shape[1] - 1))
    slips = np.arange(lanes, dtype=np.int64) % 4
    rng = seed_lanes(0, lanes)
    random_walk(tables.next_state, tables.flags, slips, 1.0, 10, 300, rng)  # compile
    dt = _timed(random_walk, tables.next_state, tables.flags, slips, 1.0, steps, 300, rng)
    dt_p = _timed(random_walk, tables.next_state, tables.flags, slips, 0.5, steps, 300, rng)

    env = gym.make(ffrepro.ENV_ID, slip=2)
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 4, gym_steps)

    def gym_loop():
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()

    dt_gym = _timed(gym_loop)
    return {
        "env_core_lane_steps_per_s": lanes * steps / dt,
        "env_core_stochastic_slip_lane_steps_per_s": lanes * steps / dt_p,
        "env_gymnasium_steps_per_s": gym_steps / dt_gym,
        "env_core_over_gymnasium": (lanes * steps / dt) / (gym_steps / dt_gym),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lanes", type=int, default=200)
    parser.add_argument("--steps", type=int, default=200_000, help="steps per lane")
    parser.add_argument("--gym-steps", type=int, default=50_000)
    args = parser.parse_args(argv)
    for name, value in bench_env(args.lanes, args.steps, args.gym_steps).items():
        print(f"{name}: {value:.4g}")


if __name__ == "__main__":
    main()
