"""``hydra/launcher=slurm`` (``pipelines/cluster.sh``): Hydra's submitit SLURM launcher, with every
key of ``hydra/launcher=submitit_slurm``, and a job that SLURM ends handled as the parallel
launcher handles a worker that dies.

A job that ends without its result (``scancel``, its time limit, a lost node) fails in one line
that names its SLURM job, how it ended and its MLflow runs: the job's own handler ends its run
KILLED on SLURM's SIGTERM (:func:`ffrepro.tracking.interrupts.stop_on_signals`), FAILED on
submitit's time-limit signal (SIGUSR2, ``signal_delay_s`` before the limit), and a run the job
could not end (SIGKILL) is marked KILLED here. The sweep's parent run fails at once, the other
jobs go on, and the sweep then exits with 1 and builds no report. (Submitit's own launcher raises
at the first such job, with a traceback, and leaves the parent run RUNNING.)

Submitit notices a job's result at once, but a job SLURM ended only when it next asks SLURM
(``sacct``), at intervals of half the job's age, then waits 15 s more for a result; here SLURM is
asked every :data:`POLL_S` seconds while a job has no result, and a job SLURM ended gets
:data:`GRACE_S` seconds for its result to appear (a shared filesystem's delay).
"""

from __future__ import annotations

import itertools
import sys
import time
from collections.abc import Sequence

from hydra.core.utils import JobReturn, JobStatus, filter_overrides
from hydra_plugins.hydra_submitit_launcher.submitit_launcher import SlurmLauncher as Submitit

#: Seconds between two questions to SLURM (one ``sacct`` for all the sweep's jobs) while the job
#: waited for has no result.
POLL_S = 10
#: Seconds a job that SLURM ended (cancelled, timed out, its node lost) has for its result to
#: appear before it counts as ended without one.
GRACE_S = 3
#: SLURM's states of a job that ran to its own end: its result is waited for as submitit does.
RAN_TO_ITS_END = ("COMPLETED", "FAILED")


def wait(job) -> bool:
    """Wait until the job has its result or SLURM says it ended; False when SLURM ended it
    (not :data:`RAN_TO_ITS_END`) and no result appeared within :data:`GRACE_S` seconds."""
    for second in itertools.count(1):
        if job.done(force_check=second % POLL_S == 0):
            break
        time.sleep(1)
    if job.state.split()[0] in RAN_TO_ITS_END:
        return True
    ends = time.monotonic() + GRACE_S
    while not job.paths.result_pickle.exists() and time.monotonic() < ends:
        time.sleep(0.5)
    return job.paths.result_pickle.exists()


class SlurmLauncher(Submitit):
    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int
               ) -> Sequence[JobReturn]:  # fmt: skip
        import submitit

        # The plugin's launch builds the executor from the config, submits the job array and
        # waits for each result in turn, raising at the first job without one. Here it only
        # submits: its map_array keeps the jobs and hands it none to wait for.
        jobs = []
        real_map_array = submitit.AutoExecutor.map_array

        def map_array(executor, *args):
            jobs.extend(real_map_array(executor, *args))
            return []

        submitit.AutoExecutor.map_array = map_array
        try:
            super().launch(job_overrides, initial_job_idx)
        finally:
            submitit.AutoExecutor.map_array = real_map_array
        results = [
            self._result(job, initial_job_idx + i, overrides)
            for i, (job, overrides) in enumerate(zip(jobs, job_overrides, strict=True))
        ]
        if None in results:  # (said in one line each; the sweep's parent run has failed)
            sys.exit(1)
        return results

    def _result(self, job, idx: int, overrides: Sequence[str]) -> JobReturn | None:
        """The job's result; None, in one line, when it failed or SLURM ended it first."""
        from submitit.core.utils import UncompletedJobError

        try:
            if not wait(job):
                raise UncompletedJobError(job.state)
            result = job.results()[0]
        except UncompletedJobError:  # no result: SLURM ended the job
            how = f"SLURM job {job.job_id} ended {job.state}"
        else:
            if result.status != JobStatus.FAILED:
                return result
            err = result._return_value  # (submitit's time-limit signal raises in the job)
            last = (str(err).strip().splitlines() or [""])[-1]
            how = f"{type(err).__name__}: {last} (SLURM job {job.job_id})"
        from ffrepro.sweep import fail_sweep
        from ffrepro.tracking import reaping, runs

        assert self.config is not None
        ended = reaping.end_slurm_job_runs(
            runs.mlflow_client(), runs.parent_run_id(self.config.hydra.sweep.dir),
            self.config.tracking.experiment, job.job_id,
        )  # fmt: skip
        print(f"ffrepro: job {idx} ({' '.join(filter_overrides(overrides))}) failed: {how}"
              f"{'; ' + ', '.join(ended) if ended else ''} (log: {job.paths.stderr})",
              file=sys.stderr, flush=True)  # fmt: skip
        fail_sweep(self.config.hydra.sweep.dir, self.config.tracking)
        return None
