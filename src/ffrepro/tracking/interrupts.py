"""Interrupts (issue 13): SIGINT and SIGTERM end this process's open MLflow runs KILLED, print one
line and exit with 128 + the signal; a signal whose exception Python dropped is raised again.

The process's state of interrupts lives here, in one place: the runs it has open (each with how
to end it, registered by :mod:`ffrepro.tracking.runs`), those it ended KILLED, the signals not yet
acted on, and whether it prints the line of an interrupt.
"""

from __future__ import annotations

import gc
import signal
import sys
import traceback
from collections.abc import Callable
from contextlib import contextmanager

KILLED = "KILLED"  # MLflow's status of a run that was interrupted

#: Runs this process opened and has not ended: run id -> a function ending it with a status.
_OPEN: dict[str, Callable[[str], None]] = {}
#: Runs this process ended KILLED on an interrupt (for the one line that says so); a launcher
#: adds those its workers ended.
_KILLED: list[str] = []
#: Whether this process prints the line of an interrupt (not in a launcher's worker process:
#: the sweep's main process prints it, for every run its workers ended).
_SAY_STOPPED = [True]
#: Signals received and not yet acted on: Python drops an exception raised where it cannot
#: propagate (a garbage-collector callback), so the next check point raises it again.
_PENDING: list[int] = []


def quiet_stops() -> None:
    """In a launcher's worker process: an interrupt ends the runs and exits, without a line."""
    _SAY_STOPPED[0] = False


def opened(run_id: str, end: Callable[[str], None]) -> None:
    """``run_id`` is open; an interrupt ends it with ``end(status)``."""
    _OPEN[run_id] = end


def open_runs() -> list[str]:
    return list(_OPEN)


def closed(run_id: str) -> None:
    _OPEN.pop(run_id, None)


def killed(run_id: str) -> None:
    """``run_id`` ended KILLED on an interrupt: the line of the interrupt names it."""
    _KILLED.append(run_id)


class Stopped(KeyboardInterrupt):
    """SIGINT or SIGTERM, raised as a KeyboardInterrupt so that the same code ends the runs."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise_stopped(signum, frame):
    _PENDING.append(signum)
    raise Stopped(signum)


def raise_pending(*_) -> None:
    """Raise :class:`Stopped` for a signal that was received but whose exception got lost."""
    if _PENDING:
        raise Stopped(_PENDING[0])


def _quiet_about_stopped(hook):
    """An unraisable-exception hook: a dropped :class:`Stopped` is raised again a moment later
    (SIGALRM) instead of printing a traceback; anything else goes to ``hook``."""

    def unraisable(info):
        ours = signal.getsignal(signal.SIGALRM) is raise_pending
        if isinstance(info.exc_value, Stopped) and ours:
            signal.setitimer(signal.ITIMER_REAL, 0.05)
        else:
            hook(info)

    return unraisable


@contextmanager
def stop_on_signals():
    """SIGINT (Ctrl-C) and SIGTERM (``timeout``, SLURM) end every MLflow run this process left
    open as KILLED, print one line and exit with 130 or 143 (128 + the signal)."""
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(sig) in (signal.SIG_IGN, None):
            continue  # ignored on purpose (nohup, a shell's background job): keep it so
        try:
            previous[sig] = signal.signal(sig, _raise_stopped)
        except ValueError:  # not the main thread: leave signals alone
            break
    if previous:
        previous[signal.SIGALRM] = signal.signal(signal.SIGALRM, raise_pending)
    hook, sys.unraisablehook = sys.unraisablehook, _quiet_about_stopped(sys.unraisablehook)
    try:
        yield
        raise_pending()
    except KeyboardInterrupt as err:
        if previous:
            signal.setitimer(signal.ITIMER_REAL, 0)
        signum = getattr(err, "signum", signal.SIGINT)
        _PENDING.clear()
        for sig in (signal.SIGINT, signal.SIGTERM):  # a second Ctrl-C must not cut the cleanup
            if sig in previous:
                signal.signal(sig, signal.SIG_IGN)
        release_interrupted(err)
        ended = _KILLED + end_open_runs(KILLED)
        what = f"MLflow run{'s' if len(ended) > 1 else ''} {', '.join(ended)} ended KILLED"
        if _SAY_STOPPED[0]:
            print(
                f"ffrepro: stopped by {signal.Signals(signum).name}{'; ' + what if ended else ''}",
                file=sys.stderr,
                flush=True,
            )
        sys.exit(128 + signum)
    finally:
        sys.unraisablehook = hook
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def release_interrupted(err: BaseException) -> None:
    """Free what the interrupted code held: an SQLite write cut short keeps its lock for as
    long as its frames live (the exception's traceback keeps them), and ending a run would
    then wait on it and fail with ``database is locked``."""
    seen = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        traceback.clear_frames(err.__traceback__)  # (frames still running are kept)
        err = err.__context__
    gc.collect()


def end_open_runs(status: str) -> list[str]:
    """End every run this process opened and has not ended; returns their ids."""
    ended = []
    for run_id, end in list(_OPEN.items()):
        try:
            end(status)
            ended.append(run_id)
        except Exception as err:  # the store may be what failed: say so, end the others
            print(f"ffrepro: could not end MLflow run {run_id}: {err}", file=sys.stderr)
        closed(run_id)
    return ended
