"""Where the parallel launcher's workers come from (``hydra/launcher=parallel``): a fork server,
one process that imports what a job imports once (the pipeline, MLflow with its SQL store, the
plotting modules: 2-3 s) and forks each worker from there, with all of it loaded.

The sweep's callback starts the server first thing (:func:`start_early`), so that it imports on
the second core while the main process opens the sweep's MLflow run; spawned workers would each
import everything again, after that, side by side. The server holds SIGINT and SIGTERM
(:mod:`ffrepro.worker_imports`), so a Ctrl-C or a SIGTERM to the whole process group leaves it
to end when the main process ends; a worker forked from it inherits the held signals and takes
them once its own handlers are in place. Where there is no fork server (Windows), the workers
are spawned.
"""

from __future__ import annotations

import multiprocessing
import sys

from omegaconf import DictConfig

LAUNCHER = "hydra_plugins.ffrepro_launcher.parallel_launcher.ParallelLauncher"


def context():
    """The multiprocessing context the workers start from: the fork server, else spawn."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["ffrepro.worker_imports"])
    return ctx


def bad_n_jobs(n_jobs) -> str | None:
    """Why ``hydra.launcher.n_jobs`` cannot be used, or None."""
    if isinstance(n_jobs, int) and not isinstance(n_jobs, bool) and (n_jobs >= 1 or n_jobs == -1):
        return None
    return f"hydra.launcher.n_jobs={n_jobs!r}: must be an integer >= 1 (or -1: one per core)"


def start_early(config: DictConfig) -> None:
    """Start the fork server now, when ``config`` runs its jobs in the parallel launcher (a bad
    ``n_jobs`` stops the sweep in one line first, before the seconds of the server's imports)."""
    if config.hydra.launcher.get("_target_") != LAUNCHER:
        return
    why = bad_n_jobs(config.hydra.launcher.get("n_jobs"))
    if why is not None:
        print(f"ffrepro: invalid config: {why}", file=sys.stderr)
        sys.exit(2)
    if context().get_start_method() == "forkserver":
        from multiprocessing import forkserver

        forkserver.ensure_running()
