"""Hostile inputs and faults, round 2 (issue 24): names that would lead outside ffrepro's folders,
the reaping race, hangs, values whose arithmetic overflows, faults that left raw tracebacks."""

import contextlib
import functools
import http.server
import os
import re
import string
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hypothesis import given, settings
from hypothesis import strategies as st
from omegaconf import OmegaConf

from ffrepro import CONF_DIR, config, memory
from ffrepro.config import ConfigError, check_paths, validate
from ffrepro.envs.maps import MapError, load_map
from ffrepro.store import NotFinite, finite
from ffrepro.sweep import report_dir
from ffrepro.tracking import reaping, records, runs
from test_faults import TINY, clean_env, ffrepro, our_lines

# --- 1. path traversal ---


@pytest.mark.parametrize(
    "name, message",
    [
        ("../../escape", "report.name='../../escape': must be a name inside the folder"),
        ("a/../../b", "report.name='a/../../b': must be a name inside the folder"),
        ("/abs/path", "report.name='/abs/path': is an absolute path"),
        ("a\x00b", "report.name='a\\x00b': contains the control character '\\x00'"),
        ("a\nb", "report.name='a\\nb': contains the control character '\\n'"),
    ],
)
def test_a_report_name_that_leaves_report_dir_is_refused_in_one_line(make_cfg, name, message):
    cfg = make_cfg()
    cfg.report.name = name
    with pytest.raises(ConfigError) as err:
        validate(cfg)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_a_nested_report_name_nests(tmp_path):
    cfg = OmegaConf.create({"report": {"dir": str(tmp_path / "reports"), "name": "a/b/c"}})
    assert report_dir(cfg, tmp_path / "multirun/x/y") == tmp_path / "reports/a/b/c"
    cfg.report.name = None  # the default: the sweep folder's last two parts
    assert report_dir(cfg, tmp_path / "multirun/x/y") == tmp_path / "reports/x_y"


def test_a_link_out_of_report_dir_is_refused(tmp_path):
    (tmp_path / "reports").mkdir()
    (tmp_path / "reports/out").symlink_to(tmp_path)
    cfg = OmegaConf.create({"report": {"dir": str(tmp_path / "reports"), "name": "out/x"}})
    with pytest.raises(ConfigError, match="^report.name='out/x': leads outside"):
        report_dir(cfg, tmp_path / "multirun/x/y")


NAMES = st.lists(
    st.one_of(st.sampled_from(["..", ".", "", "/", "~", "a", "\x00", "\n", "\x7f"]),
              st.text(string.printable.replace("$", ""), max_size=4)),
    max_size=6,
).map("".join).filter(lambda name: name != "???")  # fmt: skip
# (no "$" and not "???": OmegaConf reads "${" as an interpolation and "???" as a missing value,
# before any path is made)


@settings(max_examples=300, deadline=None)
@given(name=NAMES)
def test_no_report_name_lands_outside_report_dir(tmp_path_factory, name):
    root = tmp_path_factory.getbasetemp() / "hyp" / "reports"
    cfg = OmegaConf.create({"report": {"dir": str(root), "name": name}})
    try:
        out = report_dir(cfg, Path("/multirun/x/y"))
    except ConfigError as err:
        assert str(err).startswith("report.name=") and "\n" not in str(err)
        return
    assert out.resolve().is_relative_to(root.resolve())
    assert "\x00" not in str(out)


@functools.cache
def calibration_cfg():
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=["experiment=calibration_smoke"])


@settings(max_examples=300, deadline=None)
@given(name=NAMES)
def test_no_calibration_study_lands_outside_the_stores_calibration_folder(tmp_path_factory, name):
    """``calibration.study_name`` names the Optuna study's SQLite file in the result store."""
    from ffrepro.calibration.search import CalibrationError, check, storage

    store = tmp_path_factory.getbasetemp() / "hyp" / "store"
    cfg = calibration_cfg().copy()
    cfg.paths.store, cfg.calibration.study_name = str(store), name
    try:
        check(cfg.calibration)
    except CalibrationError as err:
        assert str(err).startswith("calibration.study_name=") and "\n" not in str(err)
        return
    path = Path(storage(cfg).removeprefix("sqlite:///"))
    assert path.resolve().is_relative_to((store / "calibration").resolve())
    assert path.name.endswith(".db") and "\x00" not in str(path)


def test_a_calibration_study_through_a_link_out_of_the_store_is_refused(tmp_path):
    from ffrepro.calibration.search import storage

    (tmp_path / "store" / "calibration").mkdir(parents=True)
    (tmp_path / "store" / "calibration" / "out").symlink_to(tmp_path)
    cfg = calibration_cfg().copy()
    cfg.paths.store, cfg.calibration.study_name = str(tmp_path / "store"), "out/x"
    with pytest.raises(ConfigError, match="^calibration.study_name='out/x': leads outside"):
        storage(cfg)
    cfg.calibration.study_name = "a/b"  # nests
    assert storage(cfg) == f"sqlite:///{tmp_path / 'store' / 'calibration' / 'a' / 'b'}.db"


def test_check_paths_refuses_a_report_name_outside_before_writing(tmp_path, monkeypatch):
    monkeypatch.setattr(runs, "USER_URI", None)
    cfg = OmegaConf.create({
        "paths": {"store": str(tmp_path / "store")}, "tracking": {"root": str(tmp_path / "ml")},
        "report": {"dir": str(tmp_path / "reports"), "name": "../escape"},
    })  # fmt: skip
    with pytest.raises(ConfigError, match="^report.name='../escape'"):
        check_paths(cfg, report=True)
    assert not (tmp_path / "escape").exists()


@pytest.mark.parametrize("subdir", ["../x${hydra.job.num}", "/tmp/x", "a/../.."])
def test_a_job_folder_outside_its_sweep_folder_is_refused(tmp_path, subdir):
    why = config.unsafe_name(subdir)
    assert why is not None
    with pytest.raises(ConfigError, match="^hydra.sweep.subdir="):
        config.inside(tmp_path, subdir, "hydra.sweep.subdir")
    assert config.unsafe_name("${hydra.job.num}") is None


@pytest.mark.parametrize("report_name, subdir, sweep_dir, message", [
    ("..", "${hydra.job.num}", None, "report.name='..': must be a name inside the folder"),
    (None, "../x", None, "hydra.sweep.subdir='../x': must be a name inside the folder"),
    (None, "0", "/dev/null/x", "hydra.sweep.dir=/dev/null/x: cannot write there (Not a dir"),
])  # fmt: skip
def test_a_sweep_whose_folders_lead_outside_stops_before_the_fork_server_and_mlflow(
    tmp_path, monkeypatch, capsys, report_name, subdir, sweep_dir, message
):
    """The folders are checked first: a refusal took 45 s under load, after the fork server's
    imports and MLflow's tables."""
    from ffrepro import sweep

    def reached(*args):
        raise AssertionError("the fork server or MLflow was reached")

    monkeypatch.setattr(sweep, "hydra_config", lambda config: None)
    monkeypatch.setattr(sweep.workers, "start_early", reached)
    monkeypatch.setattr(sweep.runs, "setup", reached)
    monkeypatch.setattr(runs, "USER_URI", None)
    cfg = OmegaConf.create({
        "paths": {"store": str(tmp_path / "store")}, "tracking": {"root": str(tmp_path / "ml")},
        "report": {"dir": str(tmp_path / "reports"), "name": report_name},
        "hydra": {"sweep": {"dir": sweep_dir or str(tmp_path / "multirun"), "subdir": subdir}},
    })  # fmt: skip
    with pytest.raises(SystemExit) as stopped:
        sweep.SweepCallback().on_multirun_start(cfg)
    assert stopped.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"ffrepro: {message}") and err.count("\n") == 1


# --- 2. the reaping race ---


@pytest.mark.slow
@pytest.mark.skipif(bool(runs.USER_URI), reason="MLFLOW_TRACKING_URI set by the user")
def test_a_run_that_finishes_while_its_process_is_checked_is_not_reaped(tmp_path, monkeypatch):
    """The race of issue 24 forced: between the search for RUNNING runs and the write, the run's
    own process ends it FINISHED and exits. Only a run still RUNNING at the write is reaped."""
    from mlflow.tracking import MlflowClient

    experiment_id = runs.setup(OmegaConf.create({"root": str(tmp_path), "experiment": "r"}))
    client = MlflowClient()
    dead = {"host": reaping.socket.gethostname(), "pid": "999999999", "process": ""}
    finished = client.create_run(experiment_id, tags=dead).info.run_id
    left = client.create_run(experiment_id, tags=dead).info.run_id

    def gone(pid, key):  # the hook between list and write: one run ends, then its process
        if client.get_run(finished).info.status == "RUNNING":
            client.set_terminated(finished, runs.FINISHED)
        return True

    monkeypatch.setattr(reaping, "_gone", gone)
    assert reaping.reap_dead_runs(client, experiment_id) == [left]
    assert client.get_run(finished).info.status == runs.FINISHED
    assert client.get_run(left).info.status == runs.KILLED


# --- 3. hangs: a server that answers /health and stalls the API; an HTML 404 (5.) ---


class _Stalling(http.server.BaseHTTPRequestHandler):
    """``/health`` answers at once; the API never does (until the test ends), or answers an
    HTML 404 (a web server that is not MLflow's)."""

    release = threading.Event()
    html = False

    def do_GET(self):
        if self.path == "/health":
            self._send(200, b"OK")
        elif self.html:
            self.send_error(404)  # (http.server's HTML page)
        else:
            self.release.wait(120)

    def _send(self, status, body):
        self.send_response(status)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args):
        pass


@pytest.fixture
def stalling_server():
    """``serve(html=False)``: the URI of such a server on 127.0.0.1."""
    servers = []

    def serve(html=False):
        handler = type("Handler", (_Stalling,), {"html": html, "release": threading.Event()})
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        server.daemon_threads = True
        threading.Thread(target=server.serve_forever, daemon=True).start()
        servers.append(server)
        return f"http://127.0.0.1:{server.server_port}"

    yield serve
    for server in servers:
        server.RequestHandlerClass.release.set()
        server.shutdown()


def test_a_server_whose_api_stalls_fails_within_the_timeout(stalling_server):
    uri = stalling_server()
    started = time.perf_counter()
    with pytest.raises(runs.TrackingError, match=f"^MLFLOW_TRACKING_URI={uri}: no MLflow"):
        runs.check_reachable(uri, 1.0)
    assert time.perf_counter() - started < 5


def test_a_server_answering_html_404s_is_refused_in_one_line(stalling_server):
    uri = stalling_server(html=True)
    with pytest.raises(runs.TrackingError) as err:
        runs.check_reachable(uri, 1.0)
    message = str(err.value)
    assert message.startswith(f"MLFLOW_TRACKING_URI={uri}: this is not an MLflow tracking server")
    assert "HTTP 404" in message and "<" not in message and "\n" not in message


def test_mlflows_http_calls_are_bounded_unless_the_environment_says_otherwise():
    out = subprocess.run(
        [sys.executable, "-c", "import os, ffrepro.tracking.runs; e = os.environ; print("
         "e['MLFLOW_HTTP_REQUEST_TIMEOUT'], e['MLFLOW_HTTP_REQUEST_MAX_RETRIES'])"],
        env={k: v for k, v in os.environ.items() if not k.startswith("MLFLOW_HTTP")}
        | {"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "5"},
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    timeout, retries = out.stdout.split()
    assert retries == "5"  # the user's own setting wins
    assert 0 < float(timeout) <= 15  # MLflow's default is 120 s a try


@pytest.mark.slow
@pytest.mark.parametrize("html", [False, True])
def test_the_cli_stops_before_any_compute_on_a_stalled_or_foreign_server(
    tmp_path, stalling_server, html
):
    uri = stalling_server(html=html)
    started = time.perf_counter()
    out = ffrepro("-m", *TINY, cwd=tmp_path, check=False,
                  env=clean_env(MLFLOW_TRACKING_URI=uri))  # fmt: skip
    assert time.perf_counter() - started < 30
    assert out.returncode == 1 and "Traceback" not in out.stderr
    lines = our_lines(out.stderr)
    assert len(lines) == 1 and lines[0].startswith(f"ffrepro: MLFLOW_TRACKING_URI={uri}: ")
    assert "<" not in lines[0]
    assert not (tmp_path / ".ffrepro").exists() and not (tmp_path / "multirun").exists()


# --- 3. counts with an upper bound; the memory a job needs ---


@pytest.mark.parametrize(
    "override, message",
    [
        ("tests=1000000000000", "tests=1000000000000: must be at most 10000"),
        ("curriculum.tasks=1000000000", "curriculum.tasks=1000000000: must be at most 100000"),
        (
            "model.given_model_samples=1000000000000",
            "model.given_model_samples=1000000000000: must be at most 1e+06",
        ),
        ("env.max_episode_steps=1000000000000", "env.max_episode_steps=1000000000000: must be"),
        ("model.hidden=1000000000000", "model.hidden=1000000000000: must be at most 1000"),
        ("model.buffer_size=1000000000000", "model.buffer_size=1000000000000: must be at most"),
        ("model.epochs=1000000000000", "model.epochs=1000000000000: must be at most"),
        ("curriculum.n_e=1000000000000", "curriculum.n_e=1000000000000: must be at most"),
        (
            "schedule.periods=[[0,1000000000000]]",
            "schedule.periods[0]: episodes 1000000000000 must be at most",
        ),
        # 4. values whose arithmetic overflows
        ("qlearning.q_init=1e308", "qlearning.q_init=1e+308: must be at most in magnitude 1e+06"),
        ("env.rewards.goal=1e308", "env.rewards.goal=1e+308: must be at most in magnitude"),
        ("shield.feedback_shield=-1e308", "shield.feedback_shield=-1e+308: must be at most in"),
        ("model.learning_rate=1e12", "model.learning_rate=1000000000000.0: must be at most in"),
        ("curriculum.enabled=maybe", "curriculum.enabled='maybe': must be true or false"),
        ("curriculum.dense_scale=-1", "curriculum.dense_scale=-1: must be a finite number in [0."),
        # the probe: the other curriculum's counts are checked too
        ("curriculum.episodes=-1", "curriculum.episodes=-1: must be an integer in [1, "),
        ("curriculum=off curriculum.n_e=0", "curriculum.n_e=0: must be an integer in [1, "),
    ],
)
def test_a_count_or_value_beyond_its_bound_is_refused_in_one_line(make_cfg, override, message):
    with pytest.raises(ConfigError) as err:
        validate(make_cfg(*override.split()))
    assert str(err.value).startswith(message) and "\n" not in str(err.value), str(err.value)


def test_the_memory_estimate_grows_with_the_counts_by_the_bytes_they_allocate(make_cfg):
    """Hand-worked: one test more adds that test's arrays; episodes add records per lane."""
    cfg = make_cfg("curriculum=off", "agent=all")  # 4 variants, 6000 pretraining episodes
    one, two = memory.job_bytes(cfg, 100), None
    cfg.tests = cfg.tests + 1
    two = memory.job_bytes(cfg, 100)
    per_test = (41 * 100 + 25 * 6000 + 48 * 1000) + 4 * (46 * 100 + 6 * 1000 + 2 * 74 * 2100)
    assert two - one == per_test


def test_a_job_needing_more_memory_than_the_machine_is_refused_with_the_estimate(
    make_cfg, monkeypatch
):
    cfg = make_cfg("env=lake12", "tests=10000", "model.given_model_samples=1000000")
    monkeypatch.setattr(memory, "machine_bytes", lambda: 2 * 2**30)
    with pytest.raises(ConfigError) as err:
        validate(cfg)
    need = memory.job_bytes(cfg, 144)
    assert str(err.value).startswith(f"the job needs about {memory.gib(need)} of memory")
    assert "more than this machine has (2.0 GiB)" in str(err.value)
    validate(make_cfg("env=lake12"))  # the defaults fit
    assert memory.job_bytes(make_cfg(), 10_000) < 2 * 2**30


# --- 4. and 5.: empty settings, a read-only store with a generated map ---


def test_an_empty_store_or_experiment_is_refused_not_taken_for_the_working_directory(
    tmp_path, monkeypatch
):
    monkeypatch.setattr(runs, "USER_URI", None)
    monkeypatch.setenv("FFREPRO_STORE", "")
    cfg = OmegaConf.create({"paths": {"store": ""}, "tracking": {"root": str(tmp_path / "ml")},
                            "report": {"dir": str(tmp_path / "r"), "name": None}})  # fmt: skip
    with pytest.raises(ConfigError, match=r"^FFREPRO_STORE= \(paths.store\): is empty"):
        check_paths(cfg)
    for name in ("", "a\x00b", "a\nb"):  # (MLflow takes a NUL, the probe found)
        with pytest.raises(runs.TrackingError, match="^tracking.experiment=.*: must be a name"):
            runs.setup(OmegaConf.create({"root": str(tmp_path / "ml"), "experiment": name}))
    assert not (tmp_path / "ml").exists()


@contextlib.contextmanager
def small_filesystem(path: Path, options: str):
    """A tmpfs mounted at ``path`` with ``options`` (``ro``, ``size=64k``: a full disk) when this
    process may mount (root); else the test is skipped."""
    path.mkdir(parents=True, exist_ok=True)
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)],
                             capture_output=True).returncode == 0  # fmt: skip
    if not mounted:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield path
    finally:
        subprocess.run(["umount", str(path)], check=True)


def test_a_read_only_store_with_a_generated_map_is_named_before_the_map_is_cached(
    make_cfg, tmp_path
):
    with small_filesystem(tmp_path / "store", "ro,size=1m") as store:
        with pytest.raises(ConfigError) as err:
            validate(make_cfg("env=generated", "env.generator.size=12", f"paths.store={store}"))
    assert str(err.value).startswith(f"paths.store={store}: cannot write there (Read-only")


def test_a_result_with_inf_or_nan_is_refused_before_it_is_stored(tmp_path):
    good = {"q": np.zeros((2, 3)), "visits": np.arange(3)}
    assert finite(good, "pretraining") is good
    bad = {"q": np.array([[0.0, np.inf], [np.nan, 1.0]]), "visits": np.arange(3)}
    with pytest.raises(NotFinite) as err:
        finite(bad, "pretraining")
    assert str(err.value).startswith("the pretraining has 2 non-finite values (inf or NaN) in 'q'")


# --- 7. store entries linked with a user's sqlite:/// URI too ---


@pytest.mark.slow
def test_store_entries_are_linked_with_a_users_sqlite_uri(tmp_path, monkeypatch):
    """MLFLOW_TRACKING_URI=sqlite:///...: the experiment's artifact location is a bare path
    (./mlruns), not a file: URI; a store entry is linked there too, not copied."""
    from mlflow.tracking import MlflowClient

    monkeypatch.chdir(tmp_path)
    uri = f"sqlite:///{tmp_path / 'user.db'}"
    monkeypatch.setattr(runs, "USER_URI", uri)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)  # (restored after: MLflow exports it)
    experiment_id = runs.setup(OmegaConf.create({"root": str(tmp_path / "x"),
                                                     "experiment": "u"}))  # fmt: skip
    entry = tmp_path / "entry.npz"
    entry.write_bytes(b"results")
    with runs.job_run(experiment_id, "links", {}) as run_id:
        runs.log(run_id, records.Logged(store_entries=[(entry, "runtime")]))
    artifact_uri = MlflowClient(uri).get_run(run_id).info.artifact_uri
    assert "://" not in artifact_uri  # (the case of issue 24: a bare path)
    linked = Path(artifact_uri).resolve() / "runtime" / "entry.npz"
    assert linked.samefile(entry) and entry.stat().st_nlink == 2


# --- 6. map paths that are not map files ---


@pytest.mark.parametrize("kind, message", [
    ("folder", "is a folder, not a map file"),
    ("fifo", "is not a regular file"),
    ("device", "is not a regular file"),
    ("missing", "no such map file"),
])  # fmt: skip
def test_a_map_path_that_is_no_map_file_says_what_it_is(tmp_path, kind, message):
    path = {"folder": tmp_path, "fifo": tmp_path / "fifo", "device": Path("/dev/zero"),
            "missing": tmp_path / "nothing.txt"}[kind]  # fmt: skip
    if kind == "fifo":
        os.mkfifo(path)
    with pytest.raises(MapError) as err:
        load_map(path)  # (a FIFO or /dev/zero read would block or never end)
    assert str(err.value).startswith(f"{path}: {message}")


# --- 6. a study's grid: a typo in a factor's key, maps that are not map seeds or twice ---


@pytest.mark.parametrize("override, message", [
    ("study.factors.num_envs.key=qlearning.num_env",
     "study.factors.num_envs.key=qlearning.num_env: no such config key (a typo?)"),
    ("study.maps=[abc]", "study.maps: 'abc' is not a map seed (env.generator.seed), an integer"),
    ("study.maps=[1,1]", "study.maps: 1 is given twice"),
    ("study.seeds=[0,0]", "study.seeds: 0 is given twice"),
    ("study.seeds=[-1]", "study.seeds: -1 is not a master seed, an integer >= 0"),
    # the probe's
    ("study.factors=abc", "study.factors='abc': must be a mapping of factor names"),
    ("study.factors.n_e=abc", "study.factors.n_e='abc': must be a mapping (key or override"),
    ("study.curricula=[maybe]", "study.curricula: 'maybe' is not a curriculum (on, off)"),
])  # fmt: skip
def test_a_study_grid_that_would_fail_its_jobs_is_refused_before_the_parent_run(
    make_cfg, override, message
):
    from ffrepro.robustness import grid

    cfg = make_cfg("experiment=robustness", override, "study.factor_maps=[1]")
    with pytest.raises(grid.StudyError) as err:
        grid.jobs(cfg)
    assert str(err.value) == message or str(err.value).startswith(message), str(err.value)


# --- a study or a search that fails after its parent run opened ends that run FAILED ---

#: The CLI with one forced fault: ``<module>.<function>`` (``sys.argv[1]``, patched in the sweep's
#: main process) raises ``sys.argv[2]`` at its ``sys.argv[3]``-th call; the rest is the command.
FORCED = """
import importlib, sys
from hydra.errors import ConfigCompositionException
from ffrepro.calibration.search import CalibrationError
where, error, nth = sys.argv[1].rsplit(".", 1), sys.argv[2], int(sys.argv[3])
owner = importlib.import_module(where[0].rsplit(":", 1)[0])
if ":" in where[0]:
    owner = getattr(owner, where[0].rsplit(":", 1)[1])
real, calls = getattr(owner, where[1]), []
def forced(*args, **kwargs):
    calls.append(1)
    if len(calls) == nth:
        raise eval(error)
    return real(*args, **kwargs)
setattr(owner, where[1], forced)
from ffrepro.__main__ import main
sys.argv[1:] = sys.argv[4:]
main()
"""
LOADER = "hydra._internal.config_loader_impl:ConfigLoaderImpl.load_sweep_config"


@pytest.mark.slow
@pytest.mark.parametrize("command, where, error, code, line", [
    ("experiment=robustness_smoke", LOADER, "ConfigCompositionException('no such key')", 2,
     "ffrepro: a job of the study does not compose (experiment=robustness_smoke "
     "env.generator.seed=1 seed=0 curriculum=off): no such key; MLflow parent run {} ended FAILED"),
    ("experiment=robustness_smoke", LOADER, "RuntimeError('a bug')", 1,
     "ffrepro: the sweep stopped on an error; MLflow run {} ended FAILED"),
    ("experiment=robustness_smoke", "ffrepro.robustness.grid.write_plan",
     "__import__('ffrepro.store').store.CannotWrite(28, 'No space left on device', 'plan.json')",
     1, "ffrepro: plan.json: cannot write it (No space left on device); MLflow parent run {} "
     "ended FAILED"),
    ("experiment=calibration_smoke", "ffrepro.calibration.search:Search.open",
     "CalibrationError('calibration.study_name=s: that study searched a, this space is b')", 2,
     "ffrepro: calibration.study_name=s: that study searched a, this space is b; MLflow parent "
     "run {} ended FAILED"),
    ("experiment=calibration_smoke", "ffrepro.calibration.search:Search.launch",
     "RuntimeError('a bug')", 1,
     "ffrepro: the sweep stopped on an error; MLflow run {} ended FAILED"),
])  # fmt: skip
def test_a_sweep_that_fails_after_its_parent_run_opened_ends_it_failed_in_one_line(
    tmp_path, command, where, error, code, line
):
    """The study's 2nd job does not compose; a bug there; its plan on a full disk; the search's
    study of another space; a bug in its first launch."""
    from mlflow.tracking import MlflowClient

    out = subprocess.run(
        [sys.executable, "-c", FORCED, where, error, "2" if where == LOADER else "1", "-m",
         command],
        cwd=tmp_path, env=clean_env(), capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow' / 'mlflow.db'}")
    (parent,) = client.search_runs([client.get_experiment_by_name("ffrepro").experiment_id])
    assert parent.data.tags["kind"] == "sweep" and parent.info.status == runs.FAILED
    assert out.returncode == code, out.stderr[-3000:]
    assert our_lines(out.stderr)[-1] == line.format(parent.info.run_id), out.stderr[-3000:]
    if "bug" not in error:  # (a bug keeps its traceback, Hydra's, above the line)
        assert len(our_lines(out.stderr)) == 1, out.stderr


@pytest.mark.skipif(bool(runs.USER_URI), reason="MLFLOW_TRACKING_URI set by the user")
def test_a_run_left_open_by_an_error_ends_failed_but_not_one_another_process_ended(
    tmp_path, capsys
):
    from mlflow.tracking import MlflowClient

    experiment_id = runs.setup(OmegaConf.create({"root": str(tmp_path), "experiment": "o"}))
    left = runs.start_sweep(experiment_id, "left open", {}, {})
    elsewhere = runs.start_sweep(experiment_id, "ended by a worker", {}, {})
    MlflowClient().set_terminated(elsewhere, runs.FINISHED)
    capsys.readouterr()
    assert runs.fail_left_open() == [left]
    assert capsys.readouterr().err == (
        f"ffrepro: the sweep stopped on an error; MLflow run {left} ended FAILED\n"
    )
    assert MlflowClient().get_run(left).info.status == runs.FAILED
    assert MlflowClient().get_run(elsewhere).info.status == runs.FINISHED
    assert runs.fail_left_open() == []  # (both forgotten)


# --- 5. a full disk: one line naming the file, nothing half-written ---


def test_a_full_disk_names_the_file_and_leaves_the_old_one_whole(tmp_path):
    from ffrepro.report.tables import write_csv
    from ffrepro.store import CannotWrite, read_npz, write_npz, write_text

    with small_filesystem(tmp_path / "full", "size=64k") as disk:
        write_npz(disk / "entry.npz", {"a": np.arange(10)})
        write_csv([{"x": 1}], disk / "table.csv")
        big = np.random.default_rng(0).random(100_000)  # 800 kB, incompressible
        with pytest.raises(CannotWrite) as err:
            write_npz(disk / "entry.npz", {"a": big})
        assert str(err.value) == f"{disk / 'entry.npz'}: cannot write it (No space left on device)"
        assert read_npz(disk / "entry.npz")["a"].tolist() == list(range(10))  # the old one
        with pytest.raises(CannotWrite, match=r"table.csv: cannot write it \(No space left"):
            write_csv([{"x": "y" * 100}] * 1000, disk / "table.csv")
        assert (disk / "table.csv").read_text().split() == ["x", "1"]
        with pytest.raises(CannotWrite, match=r"summary.md: cannot write it"):
            write_text(disk / "summary.md", "z" * 100_000)
        assert not (disk / "summary.md").exists()
        assert sorted(p.name for p in disk.iterdir()) == ["entry.npz", "table.csv"]  # no temps


# --- 5. a report folder replaced whole (the calibration's report, from its committed outcome) ---

OUTCOME = Path(__file__).resolve().parents[1] / "reports" / "calibration" / "calibration.json"
BUILT = ["README.md", "calibration.png", "reading/best.yaml", "run.json", "summary.md",
         "trials.csv"]  # fmt: skip


def files_of(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def an_old_report(out: Path) -> dict[str, bytes]:
    """An older report in ``out``, with a file written by hand; what it holds."""
    (out / "reading").mkdir(parents=True)
    for name in BUILT:
        (out / name).write_text(f"the old {name}\n")
    (out / "NOTES.md").write_text("## How this run was made\n\nBy hand.\n")
    return files_of(out)


@pytest.mark.parametrize("exchange", [True, False])  # False: a system without renameat2
def test_a_report_that_fails_late_leaves_the_old_one_and_a_rebuild_keeps_hand_written_files(
    tmp_path, monkeypatch, exchange
):
    from ffrepro import store
    from ffrepro.calibration import report
    from ffrepro.store import CannotWrite

    if not exchange:
        monkeypatch.setattr(store, "_exchange", lambda a, b: False)
    out = tmp_path / "reports" / "calibration"
    old = an_old_report(out)
    write_text = report.write_text

    def full_at_the_last_file(path, text):
        if path.name == "run.json":  # (written last: every other file is written by then)
            raise CannotWrite(28, "No space left on device", str(path))
        return write_text(path, text)

    monkeypatch.setattr(report, "write_text", full_at_the_last_file)
    with pytest.raises(CannotWrite) as err:
        report.build(OUTCOME, out, None)
    assert str(err.value) == f"{out / 'run.json'}: cannot write it (No space left on device)"
    assert files_of(out) == old  # byte for byte
    assert os.listdir(out.parent) == ["calibration"]  # nothing half-built beside it
    monkeypatch.setattr(report, "write_text", write_text)
    files = report.build(OUTCOME, out, None)
    assert sorted(files) == [out / name for name in BUILT]
    new = files_of(out)
    assert sorted(new) == sorted([*BUILT, "NOTES.md"]) and new["NOTES.md"] == old["NOTES.md"]
    assert all(new[name] != old[name] for name in BUILT)
    assert new["summary.md"].startswith(b"# Calibration: how close")
    assert os.listdir(out.parent) == ["calibration"]


def test_two_folders_exchange_their_names_in_one_step(tmp_path):
    from ffrepro.store import _exchange

    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        (tmp_path / name / f"{name}.txt").write_text(name)
    assert _exchange(tmp_path / "a", tmp_path / "b")  # (Linux: renameat2 on a local disk)
    assert os.listdir(tmp_path / "a") == ["b.txt"] and os.listdir(tmp_path / "b") == ["a.txt"]


def test_a_report_on_a_full_disk_names_the_file_and_leaves_the_old_report(tmp_path):
    from ffrepro.calibration import report
    from ffrepro.store import CannotWrite

    with small_filesystem(tmp_path / "reports", "size=64k") as reports:
        out = reports / "calibration"
        old = an_old_report(out)
        with pytest.raises(CannotWrite) as err:  # (trials.csv, 26 kB, or the figure, 66 kB)
            report.build(OUTCOME, out, None)
        named, why = str(err.value).split(": ", 1)  # the file it was to become, not a draft's
        assert Path(named).parent == out and Path(named).name in BUILT
        assert why == "cannot write it (No space left on device)"
        assert files_of(out) == old
        assert os.listdir(reports) == ["calibration"]


@pytest.mark.skipif(bool(runs.USER_URI), reason="MLFLOW_TRACKING_URI set by the user")
@pytest.mark.parametrize("how", ["artifacts", "store_entries"])  # (an entry: copied, not linked)
def test_mlflows_copy_on_a_full_artifact_store_is_one_line_and_fails_the_run(tmp_path, how):
    from mlflow.tracking import MlflowClient

    from ffrepro.store import CannotWrite

    big = tmp_path / "big.npz"
    big.write_bytes(np.random.default_rng(0).bytes(800_000))
    with small_filesystem(tmp_path / "ml" / "artifacts", "size=64k") as store:
        experiment_id = runs.setup(OmegaConf.create({"root": str(tmp_path / "ml"),
                                                         "experiment": "full"}))  # fmt: skip
        logged = records.Logged(**{how: [(big, "runtime")]})
        with pytest.raises(CannotWrite) as err:
            with runs.job_run(experiment_id, "full", {}) as run_id:
                runs.log(run_id, logged)
        folder = store / run_id / "artifacts" / "runtime"
        assert str(err.value) == (f"{folder / 'big.npz'}: cannot write it (No space left on "
                                  f"device; MLflow's copy of {big})")  # fmt: skip
        assert MlflowClient().get_run(run_id).info.status == runs.FAILED
        assert [p for p in store.rglob("*") if p.is_file()] == []  # nothing half-copied


def test_the_sweeps_table_on_a_full_artifact_store_is_one_line(tmp_path):
    """MLflow's table of Table 2 (``log_table``, once a sweep) on a full artifact store."""
    from ffrepro.store import CannotWrite

    cell = records.Interval(value=0.1, low=0.05, high=0.2)
    results = records.SweepResults(
        table2=[records.Table2Row(variant="q", label="Q", wo_cl=cell, w_cl=cell, ratio=cell)],
        verdicts={}, note="",
    )  # fmt: skip
    with small_filesystem(tmp_path / "ml" / "artifacts", "size=64k") as store:
        experiment_id = runs.setup(OmegaConf.create({"root": str(tmp_path / "ml"),
                                                         "experiment": "full"}))  # fmt: skip
        run_id = runs.start_sweep(experiment_id, "sweep", {}, {})
        with contextlib.suppress(OSError), open(store / "filler", "wb", buffering=0) as filler:
            while True:  # (every block of the tmpfs taken)
                filler.write(b"x" * 4096)
        with pytest.raises(CannotWrite) as err:
            runs.log_sweep(run_id, results)
        assert str(err.value).startswith(f"{store / run_id / 'artifacts' / records.TABLE}: "
                                         "cannot write it (No space left on device; ")
        assert "\n" not in str(err.value)
        runs.end_run(run_id, runs.FAILED)


# --- 5. a damaged or empty MLflow database ---


@pytest.mark.slow
@pytest.mark.skipif(bool(runs.USER_URI), reason="MLFLOW_TRACKING_URI set by the user")
def test_a_truncated_mlflow_db_is_named_in_one_line_and_an_empty_one_warned_about(
    tmp_path, capsys
):
    from mlflow.tracking import MlflowClient

    experiment_id = runs.setup(OmegaConf.create({"root": str(tmp_path / "a"),
                                                     "experiment": "t"}))  # fmt: skip
    for i in range(20):
        MlflowClient().create_run(experiment_id, tags={"i": str(i) * 1000})
    data = (tmp_path / "a" / "mlflow.db").read_bytes()
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "mlflow.db").write_bytes(data[: len(data) // 3])
    with pytest.raises(runs.TrackingError) as err:
        runs.setup(OmegaConf.create({"root": str(tmp_path / "b"), "experiment": "t"}))
    message = str(err.value)
    assert message.startswith(f"{tmp_path / 'b' / 'mlflow.db'}: the MLflow database cannot be")
    assert "\n" not in message
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "mlflow.db").write_bytes(b"")
    capsys.readouterr()
    runs.setup(OmegaConf.create({"root": str(tmp_path / "c"), "experiment": "t"}))
    assert f"warning: the MLflow database {tmp_path / 'c' / 'mlflow.db'} is empty" in (
        capsys.readouterr().err
    )


# --- the probe's (tests/probe/hostile.py): tracebacks of values of the wrong kind ---


def test_a_variant_that_is_no_mapping_of_switches_is_refused_in_one_line(make_cfg):
    with pytest.raises(ConfigError, match=r"^agent.variants.x=1: must be a mapping of the "
                       r"switches shield, fear_field, adaptive_exploration$"):
        validate(make_cfg("+agent.variants.x=1"))


@pytest.mark.parametrize("override, message", [
    ("calibration.sampler_seed=abc", "calibration.sampler_seed='abc': must be an integer >= 0"),
    ("calibration.space.n_steps.key=fear_field.nsteps",
     "calibration.space.n_steps.key=fear_field.nsteps: no such config key (a typo?)"),
    ("agent=shielded", "agent.variants: a calibration trial runs all four of Table 2 (agent=all);"
     " missing adaptive, fear_field, q"),
])  # fmt: skip
def test_a_calibration_that_would_fail_its_jobs_is_refused_before_them(make_cfg, override,
                                                                        message):
    from ffrepro.calibration.search import CalibrationError, Search

    cfg = make_cfg("experiment=calibration_smoke", override)
    with pytest.raises(CalibrationError) as err:
        Search(cfg, None, [])
    assert str(err.value) == message


def test_stage_report_without_a_sweep_names_report_sweep(tmp_path, monkeypatch):
    from ffrepro import sweep

    monkeypatch.setattr(sweep.runs, "latest_sweep", lambda experiment: None)
    cfg = OmegaConf.create({"report": {"sweep": "latest"}, "tracking": {"experiment": "x"}})
    with pytest.raises(FileNotFoundError, match="^report.sweep=latest: no finished sweep"):
        sweep.find_sweep(cfg)


def test_a_study_level_no_job_can_run_stops_the_study_before_its_jobs(make_cfg, tmp_path):
    from ffrepro.robustness import grid

    study = ["experiment=robustness_smoke", f"paths.store={tmp_path}"]
    cfg = make_cfg(*study, "study.factors.n_e.levels=[20,-3]")
    composed = []

    def compose(job):
        composed.append(job)
        return make_cfg(*study, *job)

    with pytest.raises(grid.StudyError) as err:
        grid.check_jobs(grid.jobs(cfg), compose)
    assert str(err.value).startswith("curriculum.n_e=-3: must be an integer in [1, ")
    assert "(the job env.generator.seed=1 seed=0 curriculum=on study.factor=n_e" in str(
        err.value
    )
    assert len(composed) == 5  # one a level and curriculum: 2 + 2 + 1, the map 2 skipped
    grid.check_jobs(grid.jobs(make_cfg(*study)), compose)  # the defaults pass


def test_a_calibration_choice_no_job_can_run_stops_the_search_before_its_jobs(make_cfg, tmp_path):
    from ffrepro.calibration.search import candidate_jobs, check
    from ffrepro.robustness import grid

    def jobs(*overrides):
        section = make_cfg(*cal, *overrides).calibration
        return candidate_jobs(check(section), section.fit_maps, [])

    cal = ["experiment=calibration_smoke", f"paths.store={tmp_path}"]
    with pytest.raises(grid.StudyError, match=r"^fear_field.n_steps=-5: must be an integer in "
                       r"\[1, .* \(the job env.generator.seed=1 fear_field.n_steps=-5 "):
        grid.check_jobs(jobs("calibration.space.n_steps.choices=[100,-5]"),
                        lambda job: make_cfg(*cal, *job))  # fmt: skip
    jobs = jobs()  # each reading's choices, both curricula, the first map
    assert len(jobs) == 2 * 2 * 2 and all("env.generator.seed=1" in job for job in jobs)
    grid.check_jobs(jobs, lambda job: make_cfg(*cal, *job))


def test_a_full_disk_is_named_before_any_compute(tmp_path):
    """A full disk takes an empty file: the check writes a byte (the probe: Hydra's own
    multirun.yaml then failed with a traceback that named no file)."""
    with small_filesystem(tmp_path / "full", "size=64k") as disk:
        with contextlib.suppress(OSError), open(disk / "filler", "wb") as out:
            while True:
                out.write(b"\0" * 4096)
                out.flush()
        with pytest.raises(ConfigError, match=r"^hydra.sweep.dir=x: cannot write there \(No "
                           "space left on device"):
            config.writable_folder(disk / "sweep", "hydra.sweep.dir=x")


@pytest.mark.skipif(bool(runs.USER_URI), reason="MLFLOW_TRACKING_URI set by the user")
def test_an_mlflow_db_that_is_a_folder_is_named_not_retried(tmp_path):
    (tmp_path / "mlflow.db").mkdir()
    started = time.perf_counter()
    with pytest.raises(runs.TrackingError, match=f"^{tmp_path / 'mlflow.db'}: is a folder, not "
                       "the MLflow database"):
        runs.setup(OmegaConf.create({"root": str(tmp_path), "experiment": "x"}))
    assert time.perf_counter() - started < 5  # (MLflow retried for minutes)


@pytest.mark.parametrize("uri", ["foo://bar", "file:///dev/null/x"])
def test_a_tracking_uri_mlflow_cannot_use_is_named_in_one_line(tmp_path, monkeypatch, uri):
    monkeypatch.setattr(runs, "USER_URI", uri)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)  # (restored after: MLflow exports it)
    with pytest.raises(runs.TrackingError) as err:
        runs.setup(OmegaConf.create({"root": str(tmp_path), "experiment": "x"}))
    assert str(err.value).startswith(f"MLFLOW_TRACKING_URI={uri}: MLflow cannot use it (")
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("experiment, override, message", [
    ("robustness_smoke", "study.factors.n_e.levels=[20,-3]", "curriculum.n_e=-3: must be"),
    ("calibration_smoke", "calibration.space.n_steps.choices=[100,-5]",
     "fear_field.n_steps=-5: must be"),
])  # fmt: skip
def test_a_level_or_choice_no_job_can_run_stops_before_the_parent_run(
    make_cfg, tmp_path, capsys, monkeypatch, experiment, override, message
):
    from ffrepro.calibration.callback import CalibrationCallback
    from ffrepro.robustness import callback, grid
    from ffrepro.sweep import SweepCallback

    def opened(*args, **kwargs):
        raise AssertionError("the sweep's start (its parent run) was reached")

    given = [f"experiment={experiment}", f"paths.store={tmp_path}", override]
    monkeypatch.setattr(SweepCallback, "on_multirun_start", opened)
    monkeypatch.setattr(callback, "hydra_config", lambda config: None)
    monkeypatch.setattr("ffrepro.calibration.callback.hydra_config", lambda config: None)
    monkeypatch.setattr(grid, "composed", lambda job: make_cfg(*given, *job))
    start = (CalibrationCallback if "calibration" in experiment else callback.StudyCallback)()
    with pytest.raises(SystemExit) as stopped:
        start.on_multirun_start(make_cfg(*given))
    assert stopped.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"ffrepro: {message}") and err.count("\n") == 1


@pytest.mark.parametrize("name", ["a/../../b", "..", "a b", ""])
def test_a_variant_or_factor_name_that_names_no_file_is_refused(make_cfg, name):
    """They name files and MLflow keys (the probe: MLflow's traceback after the compute, a
    study that ran)."""
    from ffrepro.agents.variants import variants_from_config
    from ffrepro.robustness import grid

    with pytest.raises(ValueError, match=f"^agent.variants: {re.escape(repr(name))} is no name"):
        variants_from_config({name: {"shield": True, "fear_field": False,
                                     "adaptive_exploration": False}})  # fmt: skip
    study = OmegaConf.create({"factors": {name: {"key": "seed", "levels": [0, 1]}}})
    with pytest.raises(grid.StudyError, match=f"^study.factors: {re.escape(repr(name))} is no"):
        grid.factors(study)
