"""Fault injection (issue 13): sweeps that collide, damaged files, signals, a dead tracking
server, and bad inputs. Each fault ends in one line that names what is at fault, and leaves
nothing broken behind."""

import csv
import http.server
import json
import os
import signal
import socket
import sqlite3
import struct
import subprocess
import sys
import threading
import time
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from ffrepro import folders
from ffrepro.config import ConfigError, check_paths, declared_keys, validate
from ffrepro.envs.maps import MapError, load_map, save_map, to_desc
from ffrepro.store import CHECKSUM, Damaged, Store, read_npz, write_npz
from ffrepro.tracking import runs as tracking

TINY = ["experiment=smoke", "agent=shielded", "tests=1", "curriculum=on"]




def clean_env(**extra) -> dict:
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("MLFLOW_TRACKING_URI", "FFREPRO_STORE", "FFREPRO_MLFLOW")
    }
    return env | {"MLFLOW_DISABLE_TELEMETRY": "true"} | extra


def ffrepro(*args, cwd: Path, env=None, check=True, timeout=300):
    out = subprocess.run(
        [sys.executable, "-m", "ffrepro", *args], cwd=cwd, env=env or clean_env(),
        capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip
    if check:
        assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return out


def _sigint_default() -> None:
    """A sweep started from a terminal takes SIGINT. A shell's background job (``&``, ``nohup``)
    starts with SIGINT ignored, and ffrepro leaves it ignored, as a program should: when the
    suite itself runs in the background, its sweeps must still be started as from a terminal."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(*args, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "ffrepro", *args], cwd=cwd, env=clean_env(),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_sigint_default,
    )  # fmt: skip


def our_lines(stderr: str) -> list[str]:
    """stderr without MLflow's own log lines (it announces a new database's tables)."""
    return [line for line in stderr.splitlines() if line.strip() and " INFO mlflow" not in line]


def runs(cwd: Path) -> list[dict]:
    """Every run of the embedded store: name, status, tags (read with sqlite3, no MLflow)."""
    db = cwd / "mlflow" / "mlflow.db"
    if not db.exists():
        return []
    try:
        with sqlite3.connect(db, timeout=30) as con:
            rows = con.execute("select run_uuid, name, status from runs order by start_time")
            found = [{"id": i, "name": n, "status": s} for i, n, s in rows.fetchall()]
            for run in found:
                tags = con.execute("select key, value from tags where run_uuid = ?", (run["id"],))
                run["tags"] = dict(tags.fetchall())
    except sqlite3.OperationalError:  # the tables are being created
        return []
    return found


def wait_for(condition, what: str, timeout: float = 180):
    deadline = time.time() + timeout
    while time.time() < deadline:
        found = condition()
        if found:
            return found
        time.sleep(0.5)  # (a reader that polls too often can starve the jobs' SQLite writes)
    raise AssertionError(f"timed out waiting for {what}")


def damage(path: Path, how: str) -> None:
    data = bytearray(path.read_bytes())
    if how == "truncate":
        data = data[: len(data) // 2]
    else:  # a bit in the middle of the largest array's (compressed) bytes
        with zipfile.ZipFile(path) as archive:
            info = max(archive.infolist(), key=lambda i: i.compress_size)
        at = info.header_offset
        name_len, extra_len = struct.unpack("<HH", data[at + 26 : at + 30])
        data[at + 30 + name_len + extra_len + info.compress_size // 2] ^= 0x10
    path.write_bytes(bytes(data))


# --- 1. sweeps that start in the same second ---


def test_each_caller_of_fresh_gets_a_folder_of_its_own(tmp_path):
    base = tmp_path / "multirun" / "2026-01-01" / "12-00-00"
    with ThreadPoolExecutor(8) as pool:
        made = list(pool.map(lambda _: folders.fresh(str(base)), range(8)))
    assert sorted(made) == sorted([str(base)] + [f"{base}-{n}" for n in range(2, 9)])
    assert all(Path(m).is_dir() for m in made)


@pytest.mark.slow
def test_concurrent_first_uses_of_a_fresh_sqlite_store_do_not_crash(tmp_path):
    """Three processes set up one fresh store at the same moment (MLflow creates its tables on
    first use: unlocked, some crash with ``duplicate column name: step``)."""
    script = (
        "import sys, time; from pathlib import Path; from omegaconf import OmegaConf;"
        "from ffrepro.tracking import runs; d = Path(sys.argv[1]); (d / sys.argv[2]).touch()\n"
        "while not (d / 'go').exists(): time.sleep(0.01)\n"
        "print(runs.setup(OmegaConf.create({'root': str(d / 'mlflow'),"
        " 'experiment': 'ffrepro'})))"
    )
    procs = [
        subprocess.Popen([sys.executable, "-c", script, str(tmp_path), f"ready{i}"],
                         env=clean_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
        for i in range(3)
    ]  # fmt: skip
    wait_for(lambda: len(list(tmp_path.glob("ready*"))) == 3, "the processes to start")
    (tmp_path / "go").touch()
    outs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0] * 3, [err[-800:] for _, err in outs]
    assert len({out.strip() for out, _ in outs}) == 1  # one experiment


@pytest.mark.slow
def test_two_sweeps_in_the_same_second_get_their_own_folder_parent_and_report(tmp_path):
    """Both ask for the same folder name (as two sweeps started in one second do) on a fresh
    store."""
    same = "hydra.sweep.dir=${ffrepro.fresh:multirun/same}"
    a = start("-m", *TINY, "seed=0", same, cwd=tmp_path)
    b = start("-m", *TINY, "seed=1", same, cwd=tmp_path)
    for proc in (a, b):
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err[-3000:]
    sweeps = sorted(p.name for p in (tmp_path / "multirun").iterdir())
    assert sweeps == ["same", "same-2"]
    parent_ids = [(tmp_path / "multirun" / s / tracking.PARENT_FILE).read_text() for s in sweeps]
    found = runs(tmp_path)
    parents = {r["id"]: r for r in found if r["tags"].get("kind") == "sweep"}
    assert sorted(parents) == sorted(parent_ids)
    assert [r["status"] for r in found] == ["FINISHED"] * 4
    for sweep, parent in zip(sweeps, parent_ids, strict=True):
        children = [r for r in found if r["tags"].get("mlflow.parentRunId") == parent]
        seed = json.loads((tmp_path / "multirun" / sweep / "0" / "summary.json").read_text())
        assert [c["tags"]["seed"] for c in children] == [str(seed["seed"])]
        assert parents[parent]["tags"]["sweep_dir"] == str(tmp_path / "multirun" / sweep)
    assert sorted(p.name for p in (tmp_path / "reports").iterdir()) == [
        "multirun_same",
        "multirun_same-2",
    ]


# --- 2. a store that checks what it reads ---

ARRAYS = {"q": np.arange(12.0).reshape(3, 4), "names": np.array(["q", "shielded"]),
          "rounds": np.array(7)}  # fmt: skip


@pytest.mark.parametrize("how", ["truncate", "flip"])
def test_a_damaged_entry_is_named_in_one_line_set_aside_and_reads_as_absent(tmp_path, how, capsys):
    store = Store(tmp_path)
    big = {"q": np.random.default_rng(0).random((40, 50))}  # its middle is array data
    path = store.save("pretrain", "k", big, {"what": "test"})
    damage(path, how)
    assert store.load("pretrain", "k") is None
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and "set aside as k.npz.corrupt" in lines[0]
    assert not path.exists() and (tmp_path / "pretrain" / "k.npz.corrupt").exists()
    assert store.damaged("pretrain", "k")
    store.save("pretrain", "k", ARRAYS, {"what": "test"})  # computed again
    assert not store.damaged("pretrain", "k")
    again = store.load("pretrain", "k")
    assert set(again) == set(ARRAYS) and all(np.array_equal(again[k], ARRAYS[k]) for k in ARRAYS)


def test_every_flipped_bit_and_every_truncation_is_caught_or_harmless(tmp_path):
    """Exhaustively, on a small entry: a damaged file either raises Damaged or reads back the
    very arrays that were written (a flip in a timestamp, say)."""
    path = write_npz(tmp_path / "x.npz", ARRAYS)
    good = path.read_bytes()
    caught = 0
    for i in range(len(good)):
        data = bytearray(good)
        data[i] ^= 1 << (i % 8)  # one bit of each byte, each bit position in turn
        path.write_bytes(bytes(data))
        try:
            back = read_npz(path)
        except Damaged:
            caught += 1
            continue
        assert set(back) == set(ARRAYS), i
        assert all(np.array_equal(back[k], ARRAYS[k]) for k in ARRAYS), i
    assert caught > len(good) / 2  # most flips are caught, and none reads back wrong
    for n in range(len(good)):
        path.write_bytes(good[:n])
        with pytest.raises(Damaged):
            read_npz(path)


def test_a_whole_archive_whose_arrays_do_not_match_their_checksum_is_damaged(tmp_path):
    path = write_npz(tmp_path / "x.npz", ARRAYS)
    with np.load(path) as data:
        stored = {name: data[name] for name in data.files}
    stored["q"] = stored["q"] + 1  # a valid zip (its CRCs fit), not what was written
    np.savez_compressed(path, **stored)
    with pytest.raises(Damaged, match="checksum mismatch"):
        read_npz(path)


def test_an_entry_without_its_checksum_is_damaged_but_an_old_job_file_is_read(tmp_path):
    path = tmp_path / "old.npz"
    np.savez_compressed(path, **ARRAYS)  # as written before checksums
    with pytest.raises(Damaged, match="no checksum"):
        read_npz(path)
    assert set(read_npz(path, unchecked_ok=True)) == set(ARRAYS)
    assert CHECKSUM in np.load(write_npz(tmp_path / "new.npz", ARRAYS)).files


def test_an_interrupted_write_leaves_the_old_entry_and_no_temporary_file(tmp_path, monkeypatch):
    store = Store(tmp_path)
    store.save("runtime", "k", ARRAYS, {})

    def crash(handle, **arrays):
        handle.write(b"PK half a file")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez_compressed", crash)
    with pytest.raises(KeyboardInterrupt):
        store.save("runtime", "k", {"q": np.zeros(3)}, {})
    assert sorted(p.name for p in (tmp_path / "runtime").iterdir()) == ["k.json", "k.npz"]
    assert np.array_equal(store.load("runtime", "k")["q"], ARRAYS["q"])


def test_the_stores_entries_and_job_files_are_written_compressed(tmp_path):
    """(Issue 22: the store's entries were written uncompressed, 85 MB a job.)"""
    entry = Store(tmp_path).save("runtime", "k", ARRAYS, {})
    job_file = write_npz(tmp_path / "curves.npz", ARRAYS)
    for path in (entry, job_file):
        with zipfile.ZipFile(path) as archive:
            kinds = {info.compress_type for info in archive.infolist()}
            assert kinds == {zipfile.ZIP_DEFLATED}, path.name
    assert set(read_npz(entry)) == set(ARRAYS) | {"__dtypes__"}


LOCK_HOLDER = """
import errno, fcntl, sys, time
if sys.argv[2] == "without-flock":  # as on a filesystem that has no flock
    def flock(fd, op):
        raise OSError(errno.ENOSYS, "Function not implemented")
    fcntl.flock = flock
from ffrepro.store import Store
with Store(sys.argv[1]).locked("pretrain", "k"):
    print("held", time.time(), flush=True)
    time.sleep(float(sys.argv[3]))
print("released", time.time(), flush=True)
"""


def hold_lock(root: Path, mode: str, seconds: float) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", LOCK_HOLDER, str(root), mode, str(seconds)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=clean_env(),
    )  # fmt: skip


@pytest.mark.parametrize("mode", ["flock", "without-flock"])
def test_the_store_lock_excludes_other_processes_with_or_without_flock(tmp_path, mode):
    first = hold_lock(tmp_path, mode, 2.0)
    assert first.stdout.readline().startswith("held"), first.stderr.read()
    second = hold_lock(tmp_path, mode, 0.0)
    out_first, err = first.communicate(timeout=60)
    out_second, err2 = second.communicate(timeout=60)
    assert first.returncode == 0 and second.returncode == 0, err + err2
    released = float(out_first.split()[1])
    held_second = float(out_second.split()[1])
    assert held_second >= released


def test_a_lock_file_left_by_a_killed_process_is_taken_over_without_flock(tmp_path):
    first = hold_lock(tmp_path, "without-flock", 600)
    assert first.stdout.readline().startswith("held"), first.stderr.read()
    first.kill()
    first.wait()
    second = hold_lock(tmp_path, "without-flock", 0.0)
    out, err = second.communicate(timeout=60)
    assert second.returncode == 0 and out.startswith("held"), err


@pytest.mark.slow
def test_damaged_results_are_set_aside_and_computed_again_by_the_stages_that_read_them(tmp_path):
    """Pretraining, runtime results and a job's file of the report: each damaged file is named
    in one line and computed again, to the same numbers."""
    tiny = ["experiment=smoke", "agent=fear_field", "tests=1", "curriculum=on",
            "report.fig9_episodes_per_period=10"]  # fmt: skip
    ffrepro("-m", *tiny, "report.name=first", cwd=tmp_path)
    (job,) = list(tmp_path.glob("multirun/*/*/0"))
    first = json.loads((job / "summary.json").read_text())
    (pretrained,) = list((tmp_path / ".ffrepro" / "pretrain").glob("*.npz"))
    (runtime,) = list((tmp_path / ".ffrepro" / "runtime").glob("*.npz"))
    # stage=metrics reads the runtime results, which need the pretraining: both damaged
    damage(pretrained, "truncate")
    damage(runtime, "flip")
    out = ffrepro(*tiny, "stage=metrics", cwd=tmp_path)
    lines = our_lines(out.stderr)
    assert len(lines) == 2 and "Traceback" not in out.stderr, out.stderr
    assert str(runtime) in lines[0] and str(pretrained) in lines[1]
    assert all("set aside as" in line and "computing it again" in line for line in lines)
    (again,) = [json.loads(p.read_text()) for p in tmp_path.glob("outputs/*/*/summary.json")]
    assert again["stages"] == ["runtime", "metrics"]  # (the runtime stage pretrains)
    per_test = first["variants"]["fear_field"]["per_test"]
    assert again["variants"]["fear_field"]["per_test"] == per_test
    # stage=report reads the jobs' files and, for Fig. 9, the pretraining
    curves = read_npz(job / "curves.npz")
    damage(job / "curves.npz", "truncate")
    damage(pretrained, "flip")
    out = ffrepro("stage=report", "report.name=again", cwd=tmp_path)
    lines = our_lines(out.stderr)
    assert len(lines) == 2 and "Traceback" not in out.stderr, out.stderr
    assert str(job / "curves.npz") in lines[0] and str(pretrained) in lines[1]
    assert (job / "curves.npz.corrupt").exists()
    rebuilt = read_npz(job / "curves.npz")
    assert set(rebuilt) == set(curves)
    assert all(np.array_equal(rebuilt[k], curves[k]) for k in curves)
    reports = tmp_path / "reports"
    for name in ("table2.csv", "convergence.csv"):
        assert (reports / "again" / name).read_text() == (reports / "first" / name).read_text()
    assert (reports / "again" / "fig9.png").exists()


# --- 3. signals ---

LONG_JOBS = [*TINY, "model.epochs=300", "seed=0,1"]  # about 4 s a job: time to be interrupted


def running_job(cwd: Path):
    return next((r for r in runs(cwd) if r["status"] == "RUNNING" and "seed" in r["tags"]), None)


def alive(pid: int) -> bool:
    """Whether process ``pid`` still runs (a zombie has ended)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


@pytest.mark.slow
@pytest.mark.parametrize("launcher", ["parallel", "basic"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_sweep_ends_its_runs_killed_in_one_line(tmp_path, sig, launcher):
    """Under the parallel launcher (the default) the signal reaches the main process while two
    jobs run in its workers: their runs and the parent end KILLED, named in one line, and no
    worker outlives the sweep. Four jobs of a few seconds: whatever the machine's load, some are
    still to run when the signal comes (a job that finished before it stays FINISHED)."""
    proc = start("-m", *LONG_JOBS[:-1], "seed=0,1,2,3", f"hydra/launcher={launcher}", cwd=tmp_path)
    wait_for(lambda: running_job(tmp_path), "a job's run")
    if launcher == "parallel":  # two jobs started (their pretraining takes seconds)
        wait_for(lambda: len([r for r in runs(tmp_path) if r["status"] == "RUNNING"
                              and "seed" in r["tags"]]) == 2, "two jobs' runs")  # fmt: skip
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, err[-3000:]
    lines = our_lines(err)
    assert len(lines) == 1 and lines[0].startswith(f"ffrepro: stopped by {sig.name}"), err
    by_id = {r["id"]: r for r in runs(tmp_path)}
    jobs = [r for r in by_id.values() if "seed" in r["tags"]]
    killed = [r for r in jobs if r["status"] == "KILLED"]
    assert {r["status"] for r in jobs} <= {"KILLED", "FINISHED"}
    assert 1 <= len(killed) <= (2 if launcher == "parallel" else 1)
    assert all(r["id"] in lines[0] for r in killed), lines[0]
    (parent,) = [r for r in by_id.values() if r["tags"].get("kind") == "sweep"]
    assert parent["status"] == "KILLED" and parent["id"] in lines[0]
    assert "RUNNING" not in {r["status"] for r in by_id.values()}
    pids = {int(r["tags"]["pid"]) for r in jobs}
    assert (pids != {proc.pid}) == (launcher == "parallel")  # (the jobs ran in workers)
    assert not any(alive(pid) for pid in pids)


@pytest.mark.slow
def test_a_killed_sweep_is_marked_killed_next_time_and_its_rerun_completes(tmp_path):
    """SIGKILL leaves the runs RUNNING and no worker computing on; the next use of the store
    marks the runs KILLED (their processes are gone). The same sweep run again in its folder
    completes, takes the pretraining it had finished from the store, and counts each job once."""
    # model.epochs=20000: the given models' fit makes a job last ~15 s, long enough to be seen
    # running (at the smoke's 20 epochs a job took ~3 s and could end between two polls)
    sweep = ["-m", *TINY, "model.epochs=20000", "seed=0,1", f"hydra.sweep.dir={tmp_path / 'sweep'}",
             "report.name=rerun"]  # fmt: skip
    proc = start(*sweep, "hydra.launcher.n_jobs=1", cwd=tmp_path)  # (seed 1 after seed 0)
    job = wait_for(lambda: (j := running_job(tmp_path)) and j["tags"]["seed"] == "1" and j,
                   "the second job's run")  # fmt: skip
    proc.kill()
    proc.wait()
    worker = int(job["tags"]["pid"])
    assert worker != proc.pid
    wait_for(lambda: not alive(worker), "the worker to end with its sweep", timeout=10)
    left = {r["id"]: r["status"] for r in runs(tmp_path)}
    (parent,) = [r["id"] for r in runs(tmp_path) if r["tags"].get("kind") == "sweep"]
    assert left[job["id"]] == left[parent] == "RUNNING"
    out = ffrepro(*sweep, cwd=tmp_path)
    reaped = sorted(line for line in our_lines(out.stderr) if "marked KILLED" in line)
    assert len(reaped) == 2, out.stderr
    assert any(f"({job['id']}) was left RUNNING by process {worker}," in r for r in reaped)
    assert any(f"({parent}) was left RUNNING by process {proc.pid}," in r for r in reaped)
    after = {r["id"]: r for r in runs(tmp_path)}
    assert after[job["id"]]["status"] == after[parent]["status"] == "KILLED"
    new_parent = (tmp_path / "sweep" / tracking.PARENT_FILE).read_text()
    assert after[new_parent]["status"] == "FINISHED"
    children = [r for r in after.values() if r["tags"].get("mlflow.parentRunId") == new_parent]
    assert sorted(c["tags"]["seed"] for c in children) == ["0", "1"]
    summaries = [json.loads(p.read_text()) for p in sorted(tmp_path.glob("sweep/*/summary.json"))]
    assert [s["seed"] for s in summaries] == [0, 1]
    assert summaries[0]["pretrain"]["cached"] is True  # finished before the kill
    with open(tmp_path / "reports" / "rerun" / "table2.csv") as handle:
        rows = [r for r in csv.DictReader(handle) if r["measure"] == "unsafe_pct_steps"]
    assert [r["tests_on"] for r in rows] == ["2"]  # two jobs of one test each, once each


@pytest.mark.slow
def test_a_worker_that_dies_fails_its_job_in_one_line_and_the_others_finish(tmp_path):
    proc = start("-m", *LONG_JOBS, cwd=tmp_path)
    jobs = wait_for(lambda: len(found := [r for r in runs(tmp_path) if "seed" in r["tags"]]) == 2
                    and found, "both jobs' runs")  # fmt: skip
    victim = next(r for r in jobs if r["tags"]["seed"] == "0")
    worker = int(victim["tags"]["pid"])
    assert worker != proc.pid
    os.kill(worker, signal.SIGKILL)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 1, err[-3000:]
    assert "Traceback" not in err
    lines = our_lines(err)
    died = [line for line in lines if f"its worker process {worker} died" in line]
    assert len(died) == 1 and "killed by SIGKILL" in died[0] and "seed=0" in died[0], err
    assert any(f"({victim['id']}) was left RUNNING by process {worker}," in x for x in lines)
    by_id = {r["id"]: r for r in runs(tmp_path)}
    assert by_id[victim["id"]]["status"] == "KILLED"
    (other,) = [r for r in jobs if r is not victim]
    assert by_id[other["id"]]["status"] == "FINISHED"
    (parent,) = [r for r in by_id.values() if r["tags"].get("kind") == "sweep"]
    assert parent["status"] == "FAILED"
    assert not (tmp_path / "reports").exists() or not any((tmp_path / "reports").iterdir())


@pytest.mark.slow
@pytest.mark.parametrize("n_jobs, shown", [("0", "0"), ("two", "'two'")])
def test_a_bad_number_of_workers_fails_the_sweep_in_one_line(tmp_path, n_jobs, shown):
    started = time.perf_counter()
    out = ffrepro("-m", *TINY, f"hydra.launcher.n_jobs={n_jobs}", cwd=tmp_path, check=False)
    elapsed = time.perf_counter() - started
    assert out.returncode == 2 and "Traceback" not in out.stderr
    lines = our_lines(out.stderr)
    assert len(lines) == 1 and lines[0].startswith(
        f"ffrepro: invalid config: hydra.launcher.n_jobs={shown}: must be an integer >= 1"
    ), out.stderr
    assert runs(tmp_path) == []  # refused before the fork server and the sweep's parent run
    assert elapsed < 20  # (5-8 s; 22-25 s when the fork server started first)


# --- 4. an unreachable tracking server ---


class _Quiet(http.server.BaseHTTPRequestHandler):
    """MLflow's answer to an experiment it does not have: a 404 whose body is its JSON error."""

    def do_GET(self):
        body = b'{"error_code": "RESOURCE_DOES_NOT_EXIST", "message": "no such experiment"}'
        self.send_response(404)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args):
        pass


def test_a_server_that_answers_mlflows_json_is_reachable():
    server = http.server.HTTPServer(("127.0.0.1", 0), _Quiet)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        tracking.check_reachable(f"http://127.0.0.1:{server.server_port}")  # its 404 answers
    finally:
        server.shutdown()


def test_a_server_that_never_answers_fails_within_the_timeout():
    with socket.socket() as listener:  # accepts connections (the backlog), never replies
        listener.bind(("127.0.0.1", 0))
        listener.listen(8)
        started = time.perf_counter()
        with pytest.raises(tracking.TrackingError, match="MLFLOW_TRACKING_URI=http://127"):
            tracking.check_reachable(f"http://127.0.0.1:{listener.getsockname()[1]}", 1.0)
        assert time.perf_counter() - started < 5


@pytest.mark.slow
@pytest.mark.parametrize("multirun", [False, True])
def test_a_dead_tracking_server_stops_before_any_compute_in_one_line(tmp_path, multirun):
    started = time.perf_counter()
    out = ffrepro(*(["-m"] if multirun else []), *TINY, cwd=tmp_path, check=False,
                  env=clean_env(MLFLOW_TRACKING_URI="http://127.0.0.1:9"))  # fmt: skip
    elapsed = time.perf_counter() - started
    assert out.returncode == 1
    lines = our_lines(out.stderr)
    assert len(lines) == 1 and lines[0].startswith(
        "ffrepro: MLFLOW_TRACKING_URI=http://127.0.0.1:9"
    )
    assert "Traceback" not in out.stderr
    assert not (tmp_path / ".ffrepro").exists() and not (tmp_path / "multirun").exists()
    assert elapsed < 30  # (10 s on an idle machine: the start of Python is most of it)


# --- 5. inputs ---


@pytest.mark.parametrize(
    "override, message",
    [
        ("env.rewards.goal=inf", "env.rewards.goal=inf: must be a finite number"),
        ("env.rewards.hole=-inf", "env.rewards.hole=-inf: must be a finite number"),
        ("env.rewards.step=nan", "env.rewards.step=nan: must be a finite number"),
        ("env.rewards.hole=5", "env.rewards.hole=5: must be below env.rewards.step=-0.01"),
        ("env.rewards.goal=-1", "env.rewards.goal=-1: must be above env.rewards.step=-0.01"),
        ("schedule.periods=[[a,10]]", "schedule.periods[0]: slip 'a' is not allowed"),
        ("schedule.periods=[[0,b]]", "schedule.periods[0]: episodes 'b' must be >= 1"),
        ("schedule.periods=5", "schedule.periods=5: expected a list of [slip, episodes] pairs"),
        ("schedule.periods=[0,10]", "schedule.periods[0] = 0: expected [slip, episodes]"),
        ("report.fig8_forms=none", "report.fig8_forms='none': must be a list"),
        ("fear_field.safety_factor=inf", "fear_field.safety_factor=inf: must be a finite number"),
        ("+qlearning.alpah=0.5", "qlearning.alpah: no such key, nothing reads it"),
        ("+env.rewards.lava=-5", "env.rewards.lava: no such key"),
        ("~qlearning.alpha", "qlearning.alpha: missing"),
    ],
)
def test_a_bad_value_is_refused_with_a_message_naming_its_setting(make_cfg, override, message):
    with pytest.raises(ConfigError) as err:
        validate(make_cfg(override))
    assert message in str(err.value) and "\n" not in str(err.value)


def test_new_variants_and_labels_of_ones_own_are_allowed(make_cfg):
    variant = [
        f"+agent.variants.mine.{k}={v}"
        for k, v in (("shield", "true"), ("fear_field", "false"), ("adaptive_exploration", "false"))
    ]
    validate(make_cfg("agent=q", *variant, "+note=baseline"))
    # a key that any file in conf/ declares is known, whichever option is chosen
    assert {"curriculum.dense_scale", "schedule.periods", "env.rewards.hole"} <= declared_keys()
    validate(make_cfg("env=lake12", "+env.generator.seed=3"))  # (env=generated declares it)


def test_paths_that_cannot_be_written_name_their_setting(tmp_path, monkeypatch):
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")

    def paths(store, root):
        return OmegaConf.create({"paths": {"store": str(store)}, "tracking": {"root": str(root)},
                                 "report": {"dir": str(tmp_path / "reports")}})  # fmt: skip

    monkeypatch.setattr(tracking, "USER_URI", None)
    monkeypatch.setenv("FFREPRO_STORE", str(a_file))
    with pytest.raises(ConfigError, match=f"^FFREPRO_STORE={a_file} \\(paths.store\\): is a file"):
        check_paths(paths(a_file, tmp_path / "mlflow"))
    monkeypatch.delenv("FFREPRO_STORE")
    with pytest.raises(ConfigError, match=f"^paths.store={a_file}/store: cannot write there"):
        check_paths(paths(a_file / "store", tmp_path / "mlflow"))
    with pytest.raises(ConfigError, match=f"^tracking.root={a_file}/mlflow: cannot write there"):
        check_paths(paths(tmp_path / "store", a_file / "mlflow"))
    check_paths(paths(tmp_path / "store", tmp_path / "mlflow"), report=True)
    assert (tmp_path / "reports").is_dir()


def test_a_map_file_that_is_not_text_gets_one_line(tmp_path):
    binary = tmp_path / "lake.png"
    binary.write_bytes(b"SFFF\nFF\x89PNG\x00\xff\nFFFG\n")
    with pytest.raises(MapError, match=f"^{binary}:2: not a text map: byte 0x89 is not UTF-8"):
        load_map(binary)


@pytest.mark.slow
def test_bad_files_and_folders_stop_the_cli_with_one_line(tmp_path):
    binary = tmp_path / "lake.bin"
    binary.write_bytes(bytes(range(256)))
    store_file = tmp_path / "store_file"
    store_file.write_text("")
    cases = [
        ([f"env.map={binary}"], {}, "not a text map"),
        ([], {"FFREPRO_STORE": str(store_file)}, f"FFREPRO_STORE={store_file} (paths.store)"),
        ([f"tracking.root={store_file}/mlflow"], {}, f"tracking.root={store_file}/mlflow:"),
    ]
    for args, env, message in cases:
        out = ffrepro(*TINY, *args, cwd=tmp_path, env=clean_env(**env), check=False)
        assert out.returncode == 2 and "Traceback" not in out.stderr
        lines = our_lines(out.stderr)
        assert len(lines) == 1 and message in lines[0], out.stderr


def test_a_big_map_is_checked_in_seconds_and_says_so(tmp_path, capsys):
    """1000 x 1000 (a million cells; a 2000 x 2000 one takes a few seconds more): two-cell holes
    on a regular grid, every slip level has a path."""
    holes = np.zeros((1000, 1000), bool)
    holes[5:-5:10, 5:-6:10] = True
    holes[5:-5:10, 6:-5:10] = True
    path = tmp_path / "big.txt"
    save_map(to_desc(holes), path)
    started = time.perf_counter()
    desc = load_map(path)
    assert time.perf_counter() - started < 30  # (two seconds on an idle machine)
    assert len(desc) == 1000
    assert f"checking the 1000 x 1000 map {path}" in capsys.readouterr().err
