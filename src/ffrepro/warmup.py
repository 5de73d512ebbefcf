"""Compile ahead: ``python -m ffrepro.warmup`` fills the Numba cache with the machine code a job
runs, so that the first sweep after an install (or after an edit of the model code, which starts
a new cache folder) does not spend its first minute compiling.

The compiled code falls in two halves that share little: pretraining (its loop, the greedy
check, the dynamics models' training) and runtime (its loop with the shield and Fear Field
tables, and the retraining). Each half is compiled in a process of its own, both at once, by
running a few steps of it on the 12 x 12 lake: the same types as a job's, so the same machine
code. The parallel launcher does the same on a cold cache, one half per worker, before its
workers' first jobs (:func:`cold`).

The runtime half compiles both runtime loops, for the default readings and for any
(:func:`ffrepro.kernels.agent.runtime_steps`), one after the other in its process, where the
second reuses the functions the first compiled. A third process would compile them again and
save them at the same time as the runtime half, and Numba does not guard a function's cache
index against two processes saving into it at once (numba/numba#4807).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

PARTS = ("pretraining", "runtime")
#: A small job: the paper's config on the 12 x 12 lake, a few episodes of everything.
SMALL = ["env=lake12", "tests=1", "curriculum.n_e=2", "curriculum.tasks=10",
         "curriculum.episodes_after=10", "model.epochs=2", "model.given_model_samples=40",
         "model.n_dataset=30", "env.max_episode_steps=40"]  # fmt: skip


def cold(part: str | None = None) -> bool:
    """Whether Numba's cache lacks machine code of ``part`` (one of :data:`PARTS`; either, by
    default) for this copy of the source. It asks Numba's own index, as a job's first call does,
    about the function each half compiles last (so an interrupted warm-up counts as cold).
    Numba files its cache by the source file's path and checks the file's time stamp: a clone
    in another folder (or a checkout that rewrote the files) compiles again, although this code
    version's cache folder is full."""
    from ffrepro.kernels import agent

    last = {"pretraining": agent.greedy_rollouts, "runtime": agent.runtime_steps_switched}
    parts = [part] if part else PARTS
    try:
        return not all(last[p]._cache._cache_file._load_index() for p in parts)
    except AttributeError:  # (a Numba without this private index: compile, a few seconds if warm)
        return True


def compile_part(part: str) -> None:
    """Run a few steps of ``part`` (one of :data:`PARTS`) on the small lake, compiling it."""
    import numpy as np
    from hydra import compose, initialize_config_dir

    from ffrepro import CONF_DIR
    from ffrepro.agents.variants import variants_from_config
    from ffrepro.drivers.pretraining import Pretrained, PretrainSettings, fit_given_models, pretrain
    from ffrepro.drivers.runtime import adapt
    from ffrepro.envs.geometry import fear_field_set
    from ffrepro.envs.maps import load_map
    from ffrepro.envs.world import build_world
    from ffrepro.kernels.agent import Params

    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose("config", overrides=SMALL)
    world = build_world(load_map("lake12"))
    prm = Params.from_config(cfg)
    seeds = np.random.SeedSequence(0).spawn(1)
    if part == "pretraining":
        settings = PretrainSettings.from_config(cfg.curriculum, cfg.model, cfg.qlearning)
        pretrain(world, settings, prm, cfg.model, seeds)
        return
    models = fit_given_models(world, seeds, cfg.model, cfg.model.given_model_samples)
    zeros = np.zeros((1, world.n_states))
    pretrained = Pretrained(np.zeros((1, world.n_states, 4)), models.state_dict(), zeros, zeros,
                            zeros, zeros, np.zeros(1), np.zeros(1))  # fmt: skip
    variants = variants_from_config(cfg.agent.variants)
    slips = np.repeat([0, 3], 5)
    for reading in (prm, prm._replace(keep_cut_short=True)):  # the default loop, the other
        adapt(world, pretrained, variants, slips, reading, cfg.model, cfg.exploration.k_b, seeds,
              trace=True)  # fmt: skip
    fear_field_set(world.holes, 1, 1)  # (Fig. 4's S_FF, in the report)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m ffrepro.warmup", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--part", choices=PARTS, help="compile one half in this process")
    args = parser.parse_args(argv)
    if args.part:
        compile_part(args.part)
        return
    if not cold():
        print("warmup: the Numba cache of this code version is warm already")
        return
    start = time.perf_counter()
    env = os.environ | {"MLFLOW_DISABLE_TELEMETRY": "true"}
    procs = [subprocess.Popen([sys.executable, "-m", "ffrepro.warmup", "--part", part], env=env)
             for part in PARTS]  # fmt: skip
    codes = [p.wait() for p in procs]
    if any(codes):
        sys.exit(f"ffrepro: warm-up failed (exit codes {codes})")
    print(f"warmup: compiled in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
