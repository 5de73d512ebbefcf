"""``hydra/launcher=parallel`` (the default): a multirun's jobs in ``n_jobs`` local worker
processes, each job in the next free worker, with signals handled as in one process.

Hydra's joblib launcher gives the same numbers but leaves a sweep that is interrupted or killed in
a mess (its workers' runs stay RUNNING, joblib's warnings beside ffrepro's line, workers that
outlive a killed sweep). Here the sweep's main process owns its workers:

- SIGINT or SIGTERM to the main process (or to a worker: Ctrl-C reaches them all) stops every
  worker with the same signal; each ends its job's MLflow run KILLED without a word, and the main
  process prints the one line that names every run it ended, the sweep's parent run included,
  and exits with 128 + the signal (:func:`ffrepro.tracking.interrupts.stop_on_signals`).
- A worker dies with the main process (``PR_SET_PDEATHSIG`` when it is its child, else a thread
  that watches it: :func:`_die_with_main`), so a SIGKILL leaves no job computing; the runs it
  leaves RUNNING are marked KILLED the next time ffrepro uses the store, as a single process's
  are.
- A worker that dies alone (SIGKILL, out of memory) fails its job, in one line: its run is marked
  KILLED at once, the sweep's parent run FAILED, and the other jobs go on; the sweep then exits
  with 1 and builds no report.
- A job that exits (an invalid config, a missing input: ffrepro's one-line exits) stops the
  sweep with its exit code, as under the basic launcher.
- On a cold Numba cache each worker first compiles one half of the compiled code
  (:mod:`ffrepro.warmup`), so that the halves compile at the same time instead of each worker
  compiling everything. Each worker asks the cache itself, off the main process's path.

When a worker finds no job left, its core is free for the sweep's end: the main process then
imports the report's modules (:func:`ffrepro.sweep.preload_report`).

Workers are forked from a fork server that has imported what a job imports
(:mod:`ffrepro.workers`; spawned where there is none): a fresh interpreter either way, with no
inherited SQLite connection or threads. They are reused for the next job; Hydra's context
reaches them by cloudpickle, as it reaches joblib's.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from hydra.core.utils import JobReturn, configure_log, filter_overrides, setup_globals
from hydra.plugins.launcher import Launcher
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig

from ffrepro.workers import bad_n_jobs

log = logging.getLogger(__name__)

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
GRACE_SECONDS = 60.0  # for a stopped worker to end its run, before it is killed


class ParallelLauncher(Launcher):
    def __init__(self, n_jobs: int = 2) -> None:
        self.n_jobs = n_jobs
        self.config: DictConfig | None = None
        self.task_function: TaskFunction | None = None
        self.hydra_context: HydraContext | None = None

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction,
              config: DictConfig) -> None:  # fmt: skip
        self.config = config
        self.task_function = task_function
        self.hydra_context = hydra_context

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int
               ) -> Sequence[JobReturn]:  # fmt: skip
        import cloudpickle
        from hydra.core.singleton import Singleton

        setup_globals()
        assert self.config is not None and self.hydra_context is not None
        n_jobs = self.n_jobs
        why = bad_n_jobs(n_jobs)  # (the sweep's callback checks it first: without it, here)
        if why is not None:
            from ffrepro.sweep import fail_sweep

            print(f"ffrepro: invalid config: {why}", file=sys.stderr)
            fail_sweep(self.config.hydra.sweep.dir, self.config.tracking)
            sys.exit(2)
        if n_jobs == -1:
            n_jobs = os.cpu_count() or 1
        configure_log(self.config.hydra.hydra_logging, self.config.hydra.verbose)
        Path(str(self.config.hydra.sweep.dir)).mkdir(parents=True, exist_ok=True)
        jobs = [(initial_job_idx + i, list(o)) for i, o in enumerate(job_overrides)]
        log.info(f"Launching {len(jobs)} jobs locally, {n_jobs} at a time")
        for idx, overrides in jobs:
            log.info(f"\t#{idx} : {' '.join(filter_overrides(overrides))}")
        context = cloudpickle.dumps(
            (self.hydra_context, self.config, self.task_function, Singleton.get_state())
        )
        size = min(n_jobs, len(jobs))
        from ffrepro.warmup import PARTS  # on a cold cache each worker compiles one half first

        pool = _Pool(size, context, self.config, PARTS if size > 1 else ())
        try:
            return pool.run(jobs)
        except KeyboardInterrupt as err:  # SIGINT or SIGTERM, here or in a worker
            pool.stop(getattr(err, "signum", signal.SIGINT))
            raise
        except SystemExit:  # a job's one-line exit
            pool.stop(signal.SIGTERM)
            raise
        finally:
            pool.close()
            configure_log(self.config.hydra.hydra_logging, self.config.hydra.verbose)


class _Worker:
    def __init__(self, ctx, context: bytes, part: str | None = None):
        self.conn, child = ctx.Pipe()
        # the worker starts with SIGINT and SIGTERM held (a spawned one from this mask, a forked
        # one from the fork server's), and takes them once its handlers are in place: a signal
        # during its start-up is acted on, without a traceback
        held = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        try:
            self.process = ctx.Process(target=_work, args=(child, context, os.getpid(), part),
                                       name="ffrepro-worker")  # fmt: skip
            self.process.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
        child.close()
        self.job: tuple[int, list[str]] | None = None


class _Pool:
    """``size`` workers; :meth:`run` hands jobs out in order and returns their results."""

    def __init__(self, size: int, context: bytes, config: DictConfig, parts: tuple[str, ...]):
        from ffrepro import workers

        self.ctx = workers.context()
        self.context = context
        self.config = config
        self.idle = False  # a worker has had no job to take
        self.workers = [_Worker(self.ctx, context, parts[i % len(parts)] if parts else None)
                        for i in range(size)]  # fmt: skip

    def run(self, jobs: list[tuple[int, list[str]]]) -> list[JobReturn]:
        from multiprocessing.connection import wait

        import cloudpickle

        results: dict[int, JobReturn] = {}
        lost = 0
        todo = list(jobs)
        for worker in self.workers:
            self._give(worker, todo)
        while any(w.job for w in self.workers):
            ready = wait([w.conn for w in self.workers if w.job])
            for worker in [w for w in self.workers if w.conn in ready]:
                idx = worker.job[0]
                try:
                    kind, value = worker.conn.recv()
                except (EOFError, OSError):  # the worker died
                    self._lost(worker)
                    lost += 1
                    self.workers[self.workers.index(worker)] = worker = _Worker(
                        self.ctx, self.context
                    )
                    self._give(worker, todo)
                    continue
                if kind == "exit":  # the job exited (sys.exit, or a signal the worker took)
                    worker.process.join()
                    worker.job = None
                    code = value if isinstance(value, int) else 1
                    if code - 128 in (int(s) for s in STOP_SIGNALS):
                        from ffrepro.tracking.interrupts import Stopped

                        raise Stopped(code - 128)
                    sys.exit(code)
                results[idx] = cloudpickle.loads(value)
                worker.job = None
                self._give(worker, todo)
        if lost:  # (said in one line each; the sweep's parent run has failed)
            sys.exit(1)
        return [results[idx] for idx, _ in jobs]

    def _give(self, worker: _Worker, todo: list) -> None:
        if todo:
            worker.job = todo.pop(0)
            worker.conn.send(worker.job)
        elif not self.idle:  # a core is free: the report's imports run on it
            from ffrepro.sweep import preload_report

            self.idle = True
            preload_report()

    def _lost(self, worker: _Worker) -> None:
        """A job whose worker died: its runs are marked KILLED now, the sweep's parent run fails,
        one line says so."""
        from ffrepro.sweep import fail_sweep

        worker.process.join()
        code = worker.process.exitcode
        how = f"killed by {signal.Signals(-code).name}" if code and code < 0 else f"exit {code}"
        idx, overrides = worker.job
        worker.job = None
        print(f"ffrepro: job {idx} ({' '.join(filter_overrides(overrides))}) failed: its worker "
              f"process {worker.process.pid} died ({how})", file=sys.stderr, flush=True)
        fail_sweep(self.config.hydra.sweep.dir, self.config.tracking)  # (its store use marks
        # the worker's runs KILLED, one line each: tracking.reaping.reap_dead_runs)

    def stop(self, signum: int) -> None:
        """Stop every worker with ``signum``; wait for them to end their runs (killed after
        ``GRACE_SECONDS``); the runs of this sweep's jobs that ended KILLED, or that were left
        RUNNING, go into the main process's one line."""
        for sig in STOP_SIGNALS:  # a second Ctrl-C must not cut this short
            signal.signal(sig, signal.SIG_IGN)
        for worker in self.workers:
            if worker.process.is_alive():
                try:
                    os.kill(worker.process.pid, signum)
                except ProcessLookupError:
                    pass
        self._join()
        _note_killed_runs(self.config)

    def close(self) -> None:
        for worker in self.workers:
            if worker.process.is_alive():
                try:
                    worker.conn.send(None)
                except OSError:
                    pass
        self._join()
        for worker in self.workers:
            worker.conn.close()

    def _join(self) -> None:
        """Wait for every worker to end, killing one that takes over ``GRACE_SECONDS``."""
        for worker in self.workers:
            worker.process.join(GRACE_SECONDS)
            if worker.process.is_alive():
                worker.process.kill()
                worker.process.join()
            worker.job = None


def _note_killed_runs(config: DictConfig) -> None:
    """The sweep's job runs that its workers ended KILLED, and any they left RUNNING, into the
    one line of the interrupt (:func:`ffrepro.tracking.reaping.note_killed_job_runs`)."""
    from ffrepro.tracking import reaping, runs

    parent = runs.parent_run_id(config.hydra.sweep.dir)
    reaping.note_killed_job_runs(runs.mlflow_client(), parent, config.tracking.experiment)


def _die_with_main(main: int) -> None:
    """End this worker (SIGKILL) when the sweep's main process ``main`` ends, however it ends:
    at once when ``main`` is its parent (spawned), else (forked by the fork server) when a
    thread sees it gone."""
    if os.getppid() == main:
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) != 0:  # PR_SET_PDEATHSIG
                raise OSError
            if os.getppid() != main:  # it ended before the line above
                os.kill(os.getpid(), signal.SIGKILL)
            return
        except (OSError, AttributeError):
            pass
    import threading

    def watch():
        try:  # a pidfd reads as ready once the process has ended (a zombie too)
            import select

            fd = os.pidfd_open(main)
            select.select([fd], [], [])
        except (AttributeError, OSError):  # no pidfd (or ``main`` gone already): poll
            import time

            while _alive(main):
                time.sleep(0.5)
        os.kill(os.getpid(), signal.SIGKILL)

    threading.Thread(target=watch, name="ffrepro-watch-main", daemon=True).start()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


def _work(conn, context: bytes, main: int, part: str | None) -> None:
    """A worker: compile ``part`` (:mod:`ffrepro.warmup`), then run the jobs it is sent, one at a
    time, until it is sent None."""
    _die_with_main(main)
    from ffrepro.tracking import interrupts

    interrupts.quiet_stops()  # the main process prints the line of an interrupt
    code = 0
    try:
        with interrupts.stop_on_signals():
            signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
            if part:
                from ffrepro import warmup

                if warmup.cold(part):
                    print(f"ffrepro: Numba cache cold: a worker compiles the {part} loops first",
                          file=sys.stderr, flush=True)  # fmt: skip
                    warmup.compile_part(part)
            _serve(conn, context)
    except SystemExit as err:
        code = err.code if isinstance(err.code, int) else 1
        try:
            conn.send(("exit", code))
        except OSError:
            pass
    sys.exit(code)


def _serve(conn, context: bytes) -> None:
    import cloudpickle
    from hydra.core.hydra_config import HydraConfig
    from hydra.core.singleton import Singleton
    from hydra.core.utils import run_job
    from omegaconf import open_dict

    hydra_context, config, task_function, singleton_state = cloudpickle.loads(context)
    setup_globals()
    Singleton.set_state(singleton_state)
    while (job := conn.recv()) is not None:
        idx, overrides = job
        sweep_config = hydra_context.config_loader.load_sweep_config(config, overrides)
        with open_dict(sweep_config):
            sweep_config.hydra.job.id = f"{sweep_config.hydra.job.name}_{idx}"
            sweep_config.hydra.job.num = idx
        HydraConfig.instance().set_config(sweep_config)
        ret = run_job(hydra_context=hydra_context, task_function=task_function,
                      config=sweep_config, job_dir_key="hydra.sweep.dir",
                      job_subdir_key="hydra.sweep.subdir")  # fmt: skip
        try:
            blob = cloudpickle.dumps(ret)
        except Exception:  # an exception that does not pickle: its text does
            ret.return_value = RuntimeError(repr(ret._return_value))
            blob = cloudpickle.dumps(ret)
        conn.send(("done", blob))
