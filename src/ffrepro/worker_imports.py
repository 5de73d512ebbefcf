"""Imported by the parallel launcher's fork server alone (its preload, :mod:`ffrepro.workers`):
SIGINT and SIGTERM held, then what a job imports, once for every worker forked from it."""

import signal

signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})

from ffrepro import pipeline  # noqa: E402, F401
from ffrepro.report import plots  # noqa: E402, F401
from ffrepro.tracking import runs  # noqa: E402

runs.import_client()
