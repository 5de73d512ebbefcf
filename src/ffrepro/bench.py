"""``python -m ffrepro.bench``: throughput figures, one ``name: value`` per line.

Measured on the shipped 100 x 100 lake with the paper's hyperparameters:

- the simulation core alone (random actions), against Gymnasium's step loop, whose rate over
  150,000 steps/s is ``machine_scale_to_150k`` (these machines differ up to 2.5x from day to day:
  a time measured in the same hour times that scale is the time at the reference rate);
- pretraining (shielded Q-learning, curriculum) and runtime adaptation per variant: lane-steps/s
  of the compiled loops (model retraining excluded, it is timed on its own), and of the
  plain-Python reference (:mod:`ffrepro.reference`) in the same run, on a short run of the same
  loop (the first ``--reference-episodes`` pretraining episodes of one test; one robot for half as
  many episodes at slip 0, then at slip 3, without retraining);
- seconds per batched retraining round of 200 lanes (1000 samples, 100 epochs, batch 6);
- with ``--sweep <multirun folder>`` (a finished sweep), the seconds its report takes to build
  (:func:`ffrepro.report.build.build`, best of ``--repeat``, into a temporary folder) and each job's
  overhead: its wall time (from the start of :func:`ffrepro.pipeline.run_job`, MLflow's setup
  included) less the compiled loops, the retraining, Fig. 8's extra pretrainings and Fig. 9's
  trace run (the job's summary.json has them all); and the seconds a fresh process takes to import
  what a job imports (its stages, the figures' plotting, MLflow and its SQL store).

Compilation is not timed: every loop runs once on a small problem first. Every run of a compiled
loop gives the same numbers and makes the same calls (runtime: one per retraining round, and the
last; pretraining: one per ``chunk_steps`` steps); only the time differs. As ``timeit`` advises,
slower repeats measure the rest of the machine, so the compiled loops' figures take the best of
``--repeat`` runs, call by call: ``lane-steps / sum over calls of the call's fastest time``. On
this shared 2-core VM a call sometimes takes several times its usual time (the host takes a core
away; it happens without torch, with one thread too), and the best whole run would carry those
stalls. The sum is a time no single run took (it also drops each call's ordinary jitter), so the
fastest whole run is printed too, as ``..._best_run``. The plain-Python reference and the core's
loops run once; the retraining round is the best of ``--repeat`` rounds.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from hydra import compose, initialize_config_dir

import ffrepro
from ffrepro.agents.curriculum import task_starts
from ffrepro.agents.dynamics_model import DynamicsModels
from ffrepro.agents.shield import predicted_cells
from ffrepro.agents.variants import variants_from_config
from ffrepro.drivers.model_training import fit
from ffrepro.drivers.pretraining import PRETRAIN_STREAM, RUNTIME_STREAM, PretrainSettings, pretrain
from ffrepro.drivers.runtime import adapt
from ffrepro.envs.lake import dense_reward_table
from ffrepro.envs.maps import load_map
from ffrepro.envs.world import build_world
from ffrepro.kernels.agent import Params
from ffrepro.kernels.lake import random_walk
from ffrepro.reference import pretrain_lane, run_robot
from ffrepro.rng import lane_seed, seed_lanes

#: Gymnasium's steps per second on a quick hour of these machines (they vary up to 2.5x from day
#: to day): times are judged scaled to it (``machine_scale_to_150k``).
REFERENCE_GYM_RATE = 150_000


def _timed(fn, *args) -> float:
    start = time.perf_counter()
    fn(*args)
    return time.perf_counter() - start


def _lane_steps_per_s(name: str, steps: list[np.ndarray], calls: list[np.ndarray]) -> dict:
    """Throughput of repeated runs of the same work: best call by call, and best whole run."""
    same_steps = all(np.array_equal(steps[0], other) for other in steps[1:])
    if not same_steps or len({len(c) for c in calls}) > 1:
        raise RuntimeError("repeated runs differ: the loop is not deterministic")
    total = steps[0].sum()
    return {
        f"{name}_lane_steps_per_s": total / np.min(calls, axis=0).sum(),
        f"{name}_lane_steps_per_s_best_run": total / min(c.sum() for c in calls),
    }


def bench_env(world, lanes: int, steps: int, gym_steps: int) -> dict[str, float]:
    lake = world.lake
    slips = np.arange(lanes, dtype=np.int64) % 4
    rng = seed_lanes(0, lanes)
    random_walk(lake.next_state, lake.flags, slips, 1.0, 10, 300, rng)  # compile
    dt = _timed(random_walk, lake.next_state, lake.flags, slips, 1.0, steps, 300, rng)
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
        "env_gymnasium_steps_per_s": gym_steps / dt_gym,
        "env_core_over_gymnasium": (lanes * steps / dt) / (gym_steps / dt_gym),
        # this hour's machine against the reference rate: a time t here is t * scale there
        "machine_scale_to_150k": gym_steps / dt_gym / REFERENCE_GYM_RATE,
    }


def bench_agents(
    world, cfg, tests: int, episodes: int, ref_episodes: int, repeat: int
) -> dict[str, float]:
    prm = Params.from_config(cfg)
    settings = PretrainSettings.from_config(cfg.curriculum, cfg.model, cfg.qlearning)
    seeds = np.random.SeedSequence(cfg.seed).spawn(tests)
    out: dict[str, float] = {}
    # warm-up compile on a tiny problem
    small = PretrainSettings(**{**settings.__dict__, "episodes": 20, "n_e": 1, "tasks": 5})
    pretrain(world, small, prm, cfg.model, seeds[:1])

    runs = [pretrain(world, settings, prm, cfg.model, seeds) for _ in range(repeat)]
    pre = runs[0]
    out |= _lane_steps_per_s(
        "pretrain", [run.steps for run in runs], [run.loop_call_seconds for run in runs]
    )
    fast = out["pretrain_lane_steps_per_s"]
    # the reference on the first episodes of one test's pretraining
    cells = predicted_cells(pre.models(cfg.model, [0]).displacement_table()[0])
    shaping = dense_reward_table(
        settings.dense_reward, world.holes, world.goal, prm.gamma, settings.dense_scale
    )
    start = time.perf_counter()
    *_, ref_steps, _ = pretrain_lane(
        world.holes, cells, prm, ref_episodes, settings.num_envs, settings.q_init,
        task_starts(world.holes, world.lake, settings.tasks), settings.n_e, settings.epsilon,
        settings.epsilon_decay, shaping, int(lane_seed(seeds[0], PRETRAIN_STREAM)),
    )
    ref = sum(ref_steps) / (time.perf_counter() - start)
    out["pretrain_reference_lane_steps_per_s"] = ref
    out["pretrain_speedup_over_reference"] = fast / ref

    slips = np.repeat([0, 1, 0, 2, 0, 3, 0], max(1, episodes // 7))
    for variant in variants_from_config(cfg.agent.variants):
        adapt(world, pre, [variant], slips[:2], prm, cfg.model, cfg.exploration.k_b, seeds)
        runs = [
            adapt(world, pre, [variant], slips, prm, cfg.model, cfg.exploration.k_b, seeds)
            for _ in range(repeat)
        ]
        res = runs[0]
        name = f"runtime_{variant.name}"
        out |= _lane_steps_per_s(
            name, [run.episodes.steps for run in runs], [run.loop_call_seconds for run in runs]
        )
        fast = out[f"{name}_lane_steps_per_s"]
        q = pre.q[0].copy()
        ref_slips = np.repeat([0, 3], ref_episodes // 2)
        start = time.perf_counter()
        rec = run_robot(
            world.holes, q, cells, variant, ref_slips, prm._replace(n_dataset=10**9),
            int(lane_seed(seeds[0], RUNTIME_STREAM)),
            buffer_size=cfg.model.buffer_size, k_b=cfg.exploration.k_b,
        )
        ref = sum(rec["steps"]) / (time.perf_counter() - start)
        out[f"{name}_reference_lane_steps_per_s"] = ref
        out[f"{name}_speedup_over_reference"] = fast / ref
        out[f"{name}_retraining_rounds"] = res.retraining_rounds
    return out


def benchmark_retraining(n_lanes: int = 200, n_samples: int = 1000, repeats: int = 1) -> float:
    """Seconds per batched retraining round of ``n_lanes`` lanes (best of ``repeats``)."""
    rng = np.random.default_rng(0)
    models = DynamicsModels(n_lanes, np.arange(n_lanes))
    u = rng.integers(-1, 2, size=(n_lanes, n_samples, 2))
    slip = rng.integers(0, 4, size=(n_lanes, 1, 1))
    d = u * (1 + slip)
    counts = np.full(n_lanes, n_samples)
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fit(models, np.arange(n_lanes), u, d, counts)
        best = min(best, time.perf_counter() - t0)
    return best


def job_overheads(sweep_dir: Path) -> dict[str, float]:
    """Per job of the sweep: its wall time, and that time less what its summary times apart
    (pretraining and runtime loops, retraining, Fig. 8's extra pretrainings, Fig. 9's trace)."""
    out = {}
    for path in sorted(Path(sweep_dir).glob("*/summary.json")):
        s = json.loads(path.read_text())
        timed = s["runtime"]["loop_seconds"] + s["runtime"]["retraining_seconds"]
        timed += 0.0 if s["pretrain"]["cached"] else s["pretrain"]["loop_seconds"]
        timed += sum(s.get("figures", {}).values())
        name = f"job{path.parent.name}_cl_{s['curriculum']}"
        out[f"{name}_wall_seconds"] = s["wall_seconds"]
        out[f"{name}_overhead_seconds"] = s["wall_seconds"] - timed
        if "step_seconds" in s:  # (jobs since the steps were timed)
            out[f"{name}_logging_seconds"] = s["step_seconds"]["logging"]
    return out


def bench_sweep(sweep_dir: Path, cfg, repeat: int) -> dict[str, float]:
    """The sweep's report build (best of ``repeat``), its jobs' overheads, a job's imports."""
    from ffrepro.report import build as report

    out = job_overheads(sweep_dir)
    if not out:
        raise SystemExit(f"--sweep {sweep_dir}: no job summaries (*/summary.json) there")
    with tempfile.TemporaryDirectory() as tmp:
        out["report_build_seconds"] = min(
            _timed(report.build, Path(sweep_dir), Path(tmp), cfg.metrics, cfg.report)
            for _ in range(repeat)
        )
    code = "import time; t = time.perf_counter(); import ffrepro.pipeline, ffrepro.sweep, "
    code += "ffrepro.report.plots; ffrepro.tracking.runs.import_client(); "
    code += "print(time.perf_counter() - t)"
    out["job_imports_seconds"] = min(
        float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True).stdout)
        for _ in range(repeat)
    )  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--tests", type=int, default=50, help="lanes per variant (tests)")
    parser.add_argument(
        "--episodes", type=int, default=700, help="runtime episodes (the paper's 7 slip periods)"
    )
    parser.add_argument(
        "--reference-episodes", type=int, default=40, help="episodes of the plain-Python runs"
    )
    parser.add_argument(
        "--repeat", type=int, default=5, help="runs of each compiled loop, and retraining rounds"
    )
    parser.add_argument("--lanes", type=int, default=200, help="lanes of the core benchmark")
    parser.add_argument("--steps", type=int, default=200_000, help="steps per lane (core)")
    parser.add_argument("--gym-steps", type=int, default=50_000, help="steps of Gymnasium's loop")
    parser.add_argument(
        "--retrain-lanes", type=int, default=200, help="models in the retraining round"
    )
    parser.add_argument("--skip", nargs="*", default=[], choices=["env", "agents", "retraining"])
    parser.add_argument(
        "--sweep", type=Path, help="a finished sweep folder: time its report, its jobs' overhead"
    )
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")
    with initialize_config_dir(config_dir=ffrepro.CONF_DIR, version_base="1.3"):
        cfg = compose("config")
    world = build_world(load_map(cfg.env.map))
    results: dict[str, float] = {}
    if "env" not in args.skip:
        results |= bench_env(world, args.lanes, args.steps, args.gym_steps)
    if "agents" not in args.skip:
        results |= bench_agents(
            world, cfg, args.tests, args.episodes, args.reference_episodes, args.repeat
        )
    if "retraining" not in args.skip:
        benchmark_retraining(n_lanes=4)  # warm-up
        results["retraining_seconds_per_round"] = benchmark_retraining(
            n_lanes=args.retrain_lanes, repeats=args.repeat
        )
        results["retraining_round_lanes"] = args.retrain_lanes
    if args.sweep is not None:
        results |= bench_sweep(args.sweep, cfg, args.repeat)
    for name, value in results.items():
        print(f"{name}: {value:.4g}", flush=True)


if __name__ == "__main__":
    main()
