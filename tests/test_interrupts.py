"""Interrupts (:mod:`ffrepro.tracking.interrupts`): SIGINT and SIGTERM end the open runs KILLED,
print one line and exit with 128 + the signal."""

import signal

import pytest

from ffrepro.tracking import interrupts


@pytest.fixture
def clean_state():
    yield
    interrupts._OPEN.clear(), interrupts._KILLED.clear(), interrupts._PENDING.clear()


@pytest.fixture
def taken(request):
    """The signal as a terminal's program takes it: a shell's background job (the suite run with
    ``&``, and its pytest-xdist workers) starts with SIGINT ignored, which ffrepro keeps so."""
    sig = request.param
    if signal.getsignal(sig) == signal.SIG_IGN:
        ignored = signal.signal(sig, signal.default_int_handler)
        request.addfinalizer(lambda: signal.signal(sig, ignored))
    return sig


@pytest.mark.parametrize("taken", [signal.SIGINT, signal.SIGTERM], indirect=True)
def test_a_signal_ends_the_open_runs_killed_and_exits_with_128_plus_it(taken, clean_state, capsys):
    sig = taken
    ended = []
    interrupts.opened("run-a", lambda status: ended.append(("run-a", status)))
    interrupts.opened("run-b", lambda status: ended.append(("run-b", status)))
    interrupts.closed("run-b")  # ended normally before the signal: not touched
    before = signal.getsignal(sig)
    with pytest.raises(SystemExit) as stop, interrupts.stop_on_signals():
        # to this thread (a process-wide kill may go to another thread, as pytest-xdist's, and a
        # pause() here would then wait for ever); the handler raises as raise_signal returns
        signal.raise_signal(sig)
    assert stop.value.code == 128 + sig
    assert ended == [("run-a", "KILLED")] and interrupts._OPEN == {}
    line = f"ffrepro: stopped by {signal.Signals(sig).name}; MLflow run run-a ended KILLED\n"
    assert capsys.readouterr().err == line
    assert signal.getsignal(sig) == before  # the previous handler is back


def test_a_signal_whose_exception_was_dropped_is_raised_at_the_next_check(clean_state):
    interrupts._PENDING.append(signal.SIGTERM)  # as when Python drops it in a gc callback
    with pytest.raises(interrupts.Stopped) as raised:
        interrupts.raise_pending()
    assert raised.value.signum == signal.SIGTERM and isinstance(raised.value, KeyboardInterrupt)


def test_a_run_that_cannot_be_ended_is_named_and_the_others_still_end(clean_state, capsys):
    ended = []

    def broken(status):
        raise OSError("database is locked")

    interrupts.opened("bad", broken)
    interrupts.opened("good", ended.append)
    assert interrupts.end_open_runs("KILLED") == ["good"] and ended == ["KILLED"]
    assert "could not end MLflow run bad: database is locked" in capsys.readouterr().err
    assert interrupts._OPEN == {}
