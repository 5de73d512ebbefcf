"""The hostile probe (issue 24): bad inputs and faults, each one ``python -m ffrepro ...`` run as a
new user would, in a fresh folder of its own, classified by what the user sees.

    python tests/probe/hostile.py [--jobs 2] [--only PATTERN] [--timeout 60] [--list]

A case is ``refused`` (exit status != 0, stderr ends in one ``ffrepro: ...`` line that names the
key or file, no traceback), ``traceback``, ``silent`` (exit 0 for a bad input), ``hang`` (no end
within the timeout) or ``unclear`` (refused, but the message is more than one line or does not
name the key or file). Controls, inputs and faults ffrepro must take, are ``accepted`` or
``broken``. The script prints a row per case and the totals, and exits with status 1 if any case
is a traceback, a silent acceptance, a hang, a broken control or an error of the probe itself.

The numeric, boolean and string keys come from the composed smoke config (every leaf of
``experiment=smoke``, ``env=generated``); the rest is written by hand, from the issue's items.
Each case runs on the smoke overlay with one variant and one test, so that an input wrongly
accepted finishes within the timeout instead of computing for minutes.
"""

from __future__ import annotations

import argparse
import contextlib
import fnmatch
import http.server
import os
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BASE = [
    "experiment=smoke",
    "agent=shielded",
    "tests=1",
    "curriculum=on",
    "report.job_figures=false",
]
FAILURES = ("traceback", "silent", "hang", "broken", "error")
TRACEBACK = "Traceback (most recent call last)"


@dataclass
class Case:
    """One invocation. ``args`` and ``env`` may hold ``{tmp}`` (the case's folder); ``setup(tmp,
    stack)`` prepares a fault and returns more arguments and environment; ``names``: what the
    refusal must name (default: the first override's key); ``control``: ffrepro must accept it
    (and ``check(tmp, stderr)`` return None, else what is wrong)."""

    name: str
    args: list[str]
    env: dict[str, str] = field(default_factory=dict)
    setup: Callable | None = None
    names: str | None = None
    control: bool = False
    check: Callable | None = None
    base: list[str] = field(default_factory=lambda: list(BASE))
    timeout: float | None = None
    within: float | None = None  # a refusal later than this many seconds is a hang


@dataclass
class Outcome:
    case: Case
    kind: str
    seconds: float
    message: str


# --- the classifier ---


def our_lines(stderr: str) -> list[str]:
    """stderr's non-empty lines without MLflow's own log lines (it announces a new database)."""
    return [line for line in stderr.splitlines() if line.strip() and " INFO mlflow" not in line]


def classify(returncode: int | None, stdout: str, stderr: str, names: str | None,
             control: bool = False) -> tuple[str, str]:  # fmt: skip
    """``(kind, the line that decided it)`` for an ended run (``returncode`` None: it timed
    out)."""
    lines = our_lines(stderr)
    last = lines[-1] if lines else ""
    if returncode is None:
        return "hang", last
    if TRACEBACK in stderr + stdout:  # (the exception's line: the last one not indented)
        where = lines if TRACEBACK in stderr else our_lines(stdout)
        return "traceback", next(x for x in reversed(where) if not x.startswith(" "))
    if returncode == 0:
        return ("accepted" if control else "silent"), last
    if control:
        return "broken", last
    if not last.startswith("ffrepro: "):
        return "unclear", last or "(no message)"
    own = [line for line in lines if not line.startswith(("ffrepro: ", "warning: "))]
    if own:  # (the same line once per job of a multirun is one message)
        return "unclear", f"{len(own) + 1} lines: {own[0]} ... {last}"
    if names and names not in last:
        return "unclear", f"does not name {names}: {last}"
    return "refused", last


# --- running a case ---


def clean_env(extra: dict[str, str]) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("MLFLOW_", "FFREPRO_", "HYDRA_"))}  # fmt: skip
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "src"), env.get("PYTHONPATH")]))
    return env | {"MLFLOW_DISABLE_TELEMETRY": "true"} | extra


def key_of(override: str) -> str:
    return override.lstrip("+~").split("=", 1)[0]


def command(case: Case, more: list[str]) -> list[str]:
    """``python -m ffrepro``, the case's base without the keys the case sets, then its own."""
    args = case.args + more
    multirun = [a for a in args if a == "-m"]
    rest = [a for a in args if a != "-m"]
    own = {key_of(a) for a in rest}
    base = [a for a in case.base if key_of(a) not in own]
    return ["nice", "-n", "19", sys.executable, "-m", "ffrepro", *multirun, *base, *rest]


def run(case: Case, timeout: float) -> Outcome:
    tmp = Path(tempfile.mkdtemp(prefix="ffrepro-probe-"))
    work = tmp / "work"
    work.mkdir()
    with contextlib.ExitStack() as stack:
        stack.callback(shutil.rmtree, tmp, ignore_errors=True)
        try:
            more, env = case.setup(tmp, stack) if case.setup else ([], {})
        except Skip as why:
            return Outcome(case, "skipped", 0.0, str(why))
        args = [a.replace("{tmp}", str(tmp)) for a in command(case, more)]
        env = clean_env({k: v.replace("{tmp}", str(tmp)) for k, v in (case.env | env).items()})
        started = time.perf_counter()
        proc = subprocess.Popen(args, cwd=work, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, errors="replace",
                                start_new_session=True)  # fmt: skip
        limit = case.timeout or timeout
        try:
            stdout, stderr = proc.communicate(timeout=limit)
            code = proc.returncode
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)  # (its workers are in its session)
            stdout, stderr = proc.communicate()
            code = None
        seconds = time.perf_counter() - started
        names = case.names or (key_of(case.args[-1]) if case.args else None)
        names = names and names.replace("{tmp}", str(tmp))
        kind, message = classify(code, stdout, stderr, names, case.control)
        if kind == "refused" and case.within and seconds > case.within:
            kind, message = "hang", f"refused only after {seconds:.0f} s: {message}"
        if kind == "accepted" and case.check:
            wrong = case.check(tmp, stderr)
            if wrong:
                kind, message = "broken", wrong
        escaped = [p.name for p in tmp.iterdir() if p.name not in ("work", *KEPT)]
        escaped += [f"outside/{p.name}" for p in (tmp / "outside").glob("*")]
        if escaped:
            kind, message = "silent", f"wrote outside its folder: {tmp}/{escaped[0]}"
        return Outcome(case, kind, seconds, message)


def attempt(case: Case, timeout: float) -> Outcome:
    """:func:`run`, or an ``error`` outcome when the probe itself fails on the case."""
    try:
        return run(case, timeout)
    except Exception as err:
        return Outcome(case, "error", 0.0, repr(err))


#: What the setups put beside ``work/`` (anything else there was written outside the case's folder).
KEPT = ("outside", "conf", "ro", "full", "fifo", "map.txt", "afile", "adir")


class Skip(Exception):
    """A fault this machine cannot make (a mount without root)."""


# --- faults ---


@contextlib.contextmanager
def tmpfs(path: Path, options: str):
    path.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)],
                          capture_output=True)  # fmt: skip
    if done.returncode != 0:
        raise Skip("cannot mount a tmpfs (needs root)")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def mounted(sub: str, options: str, fill: bool = False):
    """A setup: a tmpfs at ``{tmp}/<sub>`` (``ro``, or full when ``fill``)."""

    def setup(tmp, stack):
        path = stack.enter_context(tmpfs(tmp / sub, options))
        if fill:
            with contextlib.suppress(OSError), open(path / "filler", "wb") as out:
                while True:
                    out.write(b"\0" * 4096)
                    out.flush()
        return [], {}

    return setup


def db_file(content: Callable[[Path], None]):
    """A setup: ``work/mlflow/mlflow.db`` made by ``content(path)``."""

    def setup(tmp, stack):
        (tmp / "work/mlflow").mkdir(parents=True)
        content(tmp / "work/mlflow/mlflow.db")
        return [], {}

    return setup


def truncated_db(path: Path) -> None:
    with sqlite3.connect(path) as con:
        con.execute("create table t (x text)")
        con.executemany("insert into t values (?)", [("x" * 1000,)] * 200)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])


class _Handler(http.server.BaseHTTPRequestHandler):
    mode = "404"
    release: threading.Event

    def do_GET(self):
        if self.path == "/health" and self.mode != "404":
            body = b"OK"
        elif self.mode == "stall":
            self.release.wait(300)
            return
        elif self.mode == "500":
            body = b"Internal Server Error"
            self.send_response(500)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)
            return
        else:
            self.send_error(404)  # (an HTML page)
            return
        self.send_response(200)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    do_POST = do_GET

    def log_message(self, *args):
        pass


def server(mode: str):
    """A setup: an HTTP server on 127.0.0.1 as MLFLOW_TRACKING_URI (``404``: HTML 404s;
    ``stall``: /health answers, the API never; ``500``: errors in plain text)."""

    def setup(tmp, stack):
        handler = type("H", (_Handler,), {"mode": mode, "release": threading.Event()})
        httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        httpd.daemon_threads = True
        threading.Thread(target=httpd.serve_forever, daemon=True).start()
        stack.callback(httpd.server_close)
        stack.callback(httpd.shutdown)
        stack.callback(handler.release.set)
        return [], {"MLFLOW_TRACKING_URI": f"http://127.0.0.1:{httpd.server_port}"}

    return setup


def closed_port(tmp, stack):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return [], {"MLFLOW_TRACKING_URI": f"http://127.0.0.1:{port}"}


def a_file(tmp, stack):
    (tmp / "afile").write_text("not a folder\n")
    return [], {}


def a_dir(tmp, stack):
    (tmp / "adir").mkdir()
    return [], {}


def a_fifo(tmp, stack):
    os.mkfifo(tmp / "fifo")
    return [], {}


def map_text(text: str):
    def setup(tmp, stack):
        (tmp / "map.txt").write_text(text)
        return [], {}

    return setup


def overlay(yaml: str):
    """A setup: a config group ``probe`` with one option (what argv cannot carry: NUL)."""

    def setup(tmp, stack):
        (tmp / "conf/probe").mkdir(parents=True)
        (tmp / "conf/probe/x.yaml").write_text("# @package _global_\n" + yaml)
        return ["hydra.searchpath=[file://{tmp}/conf]", "+probe=x"], {}

    return setup


def damaged_entry(tmp, stack):
    """A stored pretraining, truncated: the run names it, sets it aside and computes it again."""
    args = command(Case("", ["stage=pretrain"]), [])
    first = subprocess.run(args, cwd=tmp / "work", env=clean_env({}), capture_output=True,
                           text=True, timeout=300)  # fmt: skip
    entries = sorted((tmp / "work/.ffrepro").rglob("*.npz"), key=lambda p: p.stat().st_size)
    if first.returncode != 0 or not entries:
        raise Skip(f"the first run failed: {our_lines(first.stderr)[-1:]}")
    data = entries[-1].read_bytes()
    entries[-1].write_bytes(data[: len(data) // 2])
    return [], {}


def link_out(tmp, stack):
    """``reports/out``, a link to the case's ``outside/``."""
    (tmp / "outside").mkdir()
    (tmp / "work/reports").mkdir()
    (tmp / "work/reports/out").symlink_to(tmp / "outside")
    return [], {}


def said(text: str):
    def check(tmp, stderr):
        return None if text in stderr else f"stderr does not say {text!r}"

    return check


def linked(tmp, stderr):
    """Item 7: with a user's sqlite:/// URI the store's entries are hard links in ./mlruns."""
    files = [p for p in (tmp / "work/mlruns").rglob("*.npz")]
    if not files:
        return "no store entry logged in ./mlruns"
    copied = [p for p in files if p.stat().st_nlink < 2]
    return f"{len(copied)} of {len(files)} entries copied, not linked" if copied else None


# --- the catalogue ---

#: Keys whose zero is a legitimate value (0: no Fig. 9; no episodes after the curriculum).
ZERO_OK = {"curriculum.episodes_after", "report.fig9_episodes_per_period", "seed",
           "metrics.bootstrap_seed", "env.generator.seed"}  # fmt: skip
#: Float keys whose zero is not allowed.
ZERO_BAD = {"qlearning.alpha", "model.learning_rate", "metrics.confidence",
            "fear_field.safety_factor"}  # fmt: skip
#: Keys with a legitimate negative value.
SIGNED = {"qlearning.q_init"}
#: Keys any integer up to 2**63 - 1 is fine for.
SEEDS = {"seed", "metrics.bootstrap_seed", "env.generator.seed"}
#: Keys read only with the curriculum off.
CL_OFF = {"curriculum.episodes"}
#: Free names: any name but an empty one or one with control characters.
FREE = {"tracking.experiment"}
#: Leaves generated by hand below (lists, paths, names).
BY_HAND = {"paths.store", "report.dir", "report.name", "report.sweep", "tracking.root", "env.map",
           "schedule.periods", "report.fig8_forms", "metrics.claims.h4_rivals"}  # fmt: skip


def leaves() -> list[tuple[str, object]]:
    """Every leaf of the composed smoke config on a generated map, as (dotted key, value)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from ffrepro import CONF_DIR

    with initialize_config_dir(CONF_DIR, version_base="1.3"):
        cfg = compose("config", ["experiment=smoke", "env=generated"])
    found = []

    def walk(node, prefix):
        for key, value in node.items():
            if isinstance(value, dict):
                walk(value, f"{prefix}{key}.")
            else:
                found.append((f"{prefix}{key}", value))

    walk(OmegaConf.to_container(cfg, resolve=False), "")
    return found


def generated() -> list[Case]:
    """Bad values for every leaf, by its type: non-finite, a wrong type, beyond any bound,
    negative or zero where those are not allowed; a typo, empty and control characters for the
    strings."""
    cases, turn = [], 0
    for key, value in leaves():
        if (
            key in BY_HAND
            or key.startswith("agent.variants.")
            and not key.startswith("agent.variants.shielded.")
        ):
            continue
        base = list(BASE)
        if key in CL_OFF:
            base[3] = "curriculum=off"
        if key.startswith("env.generator."):
            base += ["env=generated", "env.generator.size=12"]
        if isinstance(value, bool):
            bad = ["maybe", "1", "null"][turn % 3 :] + ["maybe", "1", "null"][: turn % 3]
            bad = bad[:2]
        elif isinstance(value, int | float):
            integer = isinstance(value, int) and key not in ("fear_field.lambda_bar",)
            bad = [["nan", "inf", "-inf"][turn % 3], ["abc", "true", "[1]", "", "null"][turn % 5]]
            beyond = [str(2**64)] if key in SEEDS else ["1e308", "1000000000000"][: 1 + integer]
            if key not in SIGNED and value >= 0:
                beyond.append("-1")
            if (integer and value >= 1 and key not in ZERO_OK) or key in ZERO_BAD:
                beyond.append("0")
            if integer:
                beyond.append("2.5")
            bad.append(beyond[turn % len(beyond)])
        elif isinstance(value, str):
            bad = ["", "a\x01b"] if key in FREE else [f"{value}x", ["", "null"][turn % 2]]
        else:
            continue
        turn += 1
        cases += [Case(f"{key}={b!r}", [f"{key}={b}"], base=base) for b in bad]
    return cases


def hand() -> list[Case]:
    """The issue's items, lists, paths and names, and the faults."""
    ms = ["-m"]
    study = ["experiment=robustness_smoke"]
    cal = ["experiment=calibration_smoke"]
    cases = [
        # 1. path traversal: report, sweep and run folders, study labels, artifact names
        Case("1 report.name=../../escape", ["report.name=../../escape"]),
        Case("1 report.name=/abs (multirun)", [*ms, "report.name={tmp}/abs"]),
        Case("1 report.name=a\\nb", ["report.name=a\nb"]),
        Case("1 report.name=a\\x7fb", ["report.name=a\x7fb"]),
        Case(
            "1 report.name=NUL",
            [],
            setup=overlay('report:\n  name: "a\\0b"\n'),
            names="report.name",
        ),
        Case("1 report.name=.. (multirun)", [*ms, "report.name=.."]),
        Case("1 report.name=a/b/c (control)", ["stage=map", "report.name=a/b/c"], control=True),
        Case("1 hydra.sweep.subdir=../x", [*ms, "hydra.sweep.subdir=../x${hydra.job.num}"]),
        Case("1 hydra.sweep.subdir=/abs", [*ms, "hydra.sweep.subdir={tmp}/x${hydra.job.num}"]),
        Case("1 hydra.sweep.subdir=a/../..", [*ms, "hydra.sweep.subdir=a/../.."]),
        Case(
            "1 study factor name ..",
            [*ms, *study, "study.factors={'..':{key:seed,levels:[0,1]}}"],
            names="study.factors",
        ),
        Case("1 calibration.study_name=../../x", [*ms, *cal, "calibration.study_name=../../x"]),
        Case("1 calibration.study_name=/abs", [*ms, *cal, "calibration.study_name={tmp}/x"]),
        Case("1 calibration.study_name=", [*ms, *cal, "calibration.study_name="]),
        Case(
            "1 variant name with /",
            [
                "agent.variants={'a/../../b':{shield:true,fear_field:false,"
                "adaptive_exploration:false}}"
            ],
            names="a/../../b",
        ),
        Case(
            "1 variant name a/../../b (overlay)",
            [],
            setup=overlay(
                'agent:\n  variants:\n    "a/../../b": {shield: true, fear_field: false, '
                "adaptive_exploration: false}\n"
            ),
            names="a/../../b",
        ),
        Case(
            "1 study factor name .. (overlay)",
            ["-m", "experiment=robustness_smoke"],
            setup=overlay('study:\n  factors:\n    "..": {key: seed, levels: [0, 1]}\n'),
            names="study.factors",
        ),
        Case(
            "1 tracking.experiment with NUL",
            [],
            setup=overlay('tracking:\n  experiment: "a\\0b"\n'),
            names="tracking.experiment",
        ),
        # 3. hangs: counts without bound, memory
        Case("3 tests=1e12", ["tests=1e12"]),
        Case("3 tests=10**12", ["tests=1000000000000"]),
        Case("3 curriculum.tasks=1e9", ["curriculum.tasks=1000000000"]),
        Case("3 model.given_model_samples=1e12", ["model.given_model_samples=1000000000000"]),
        Case(
            "3 memory beyond the machine",
            ["tests=10000", "model.given_model_samples=1000000"],
            names="memory",
        ),
        Case(
            "3 qlearning.num_envs=4096 x 10000 tests",
            ["tests=10000", "qlearning.num_envs=4096", "model.buffer_size=1000000"],
            names="memory",
        ),
        # 4. values accepted that should not be
        Case("4 curriculum.enabled=maybe", ["curriculum.enabled=maybe"]),
        Case("4 curriculum.dense_scale=-1 CL on", ["curriculum.dense_scale=-1"]),
        Case("4 curriculum.dense_scale=-1 CL off", ["curriculum=off", "curriculum.dense_scale=-1"]),
        Case("4 curriculum.episodes=-1 CL on", ["curriculum.episodes=-1"]),
        Case("4 curriculum.n_e=-1 CL off", ["curriculum=off", "curriculum.n_e=-1"]),
        Case("4 env.rewards.goal=1e308", ["env.rewards.goal=1e308"]),
        Case("4 shield.feedback_shield=1e308", ["shield.feedback_shield=1e308"]),
        Case("4 model.learning_rate=1e12", ["model.learning_rate=1e12"]),
        Case("4 rewards.hole above step", ["env.rewards.hole=1"]),
        Case("4 model.n_dataset > buffer_size", ["model.n_dataset=2000"]),
        # 5. 1e12 in episode steps, model sizes, schedule episodes; an empty experiment
        Case("5 env.max_episode_steps=1e12", ["env.max_episode_steps=1000000000000"]),
        Case("5 model.hidden=1e12", ["model.hidden=1000000000000"]),
        Case("5 model.buffer_size=1e12", ["model.buffer_size=1000000000000"]),
        Case("5 model.batch_size=1e12", ["model.batch_size=1000000000000"]),
        Case("5 model.epochs=1e12", ["model.epochs=1000000000000"]),
        Case(
            "5 schedule 1e12 episodes",
            ["schedule.periods=[[0,1000000000000]]"],
            names="schedule.periods",
        ),
        Case("5 tracking.experiment=", ["tracking.experiment="]),
        # lists: the schedule, Fig. 8's forms, H4's rivals, the variants
        Case("schedule.periods=[]", ["schedule.periods=[]"]),
        Case("schedule.periods=abc", ["schedule.periods=abc"]),
        Case("schedule.periods=[[9,10]]", ["schedule.periods=[[9,10]]"], names="schedule.periods"),
        Case("schedule.periods=[[0,-1]]", ["schedule.periods=[[0,-1]]"], names="schedule.periods"),
        Case(
            "schedule.periods=[[0,nan]]", ["schedule.periods=[[0,nan]]"], names="schedule.periods"
        ),
        Case(
            "schedule.periods=[[0.5,10]]", ["schedule.periods=[[0.5,10]]"], names="schedule.periods"
        ),
        Case("schedule.periods=[[0]]", ["schedule.periods=[[0]]"], names="schedule.periods"),
        Case("schedule.periods=[[0,0]]", ["schedule.periods=[[0,0]]"], names="schedule.periods"),
        Case("report.fig8_forms=[eq99]", ["report.fig8_forms=[eq99]"]),
        Case("report.fig8_forms=none", ["report.fig8_forms=none"]),
        Case("metrics.claims.h4_rivals=[]", ["metrics.claims.h4_rivals=[]"]),
        Case("metrics.claims.h4_rivals=[q,q]", ["metrics.claims.h4_rivals=[q,q]"]),
        Case("metrics.claims.h4_rivals=[adaptive]", ["metrics.claims.h4_rivals=[adaptive]"]),
        Case("agent.variants.x=1", ["+agent.variants.x=1"], names="agent.variants"),
        Case(
            "variant fear_field without shield",
            ["+agent.variants.odd={shield:false,fear_field:true,adaptive_exploration:false}"],
            names="odd",
        ),
        Case("+qlearning.alpah=1 (typo)", ["+qlearning.alpah=1"]),
        Case("~qlearning.alpha (removed)", ["~qlearning.alpha"]),
        Case("stage=nope", ["stage=nope"]),
        Case("seed=-5", ["seed=-5"]),
        # 6. smaller ones: the launcher, the study's grid
        Case("6 hydra.launcher.n_jobs=0", [*ms, "hydra.launcher.n_jobs=0"], within=15),
        Case("6 hydra.launcher.n_jobs=-5", [*ms, "hydra.launcher.n_jobs=-5"], within=15),
        Case("6 hydra.launcher.n_jobs=abc", [*ms, "hydra.launcher.n_jobs=abc"], within=15),
        Case(
            "6 study factor key typo",
            [*ms, *study, "study.factors.n_e.key=curriculum.ne"],
            names="study.factors.n_e.key",
        ),
        Case("6 study.maps=[abc]", [*ms, *study, "study.maps=[abc]"]),
        Case("6 study.maps=[1,1]", [*ms, *study, "study.maps=[1,1]"]),
        Case("study.maps=[]", [*ms, *study, "study.maps=[]"]),
        Case("study.maps=[-1]", [*ms, *study, "study.maps=[-1]"]),
        Case("study.maps=[1e12]", [*ms, *study, "study.maps=[1e12]"]),
        Case("study.maps=abc", [*ms, *study, "study.maps=abc"]),
        Case("study.seeds=[0,0]", [*ms, *study, "study.seeds=[0,0]"]),
        Case("study.seeds=[-1]", [*ms, *study, "study.seeds=[-1]"]),
        Case("study.seeds=[nan]", [*ms, *study, "study.seeds=[nan]"]),
        Case("study.curricula=[maybe]", [*ms, *study, "study.curricula=[maybe]"]),
        Case("study.factor_maps=[x]", [*ms, *study, "study.factor_maps=[x]"]),
        Case(
            "study factor levels=[]",
            [*ms, *study, "study.factors.n_e.levels=[]"],
            names="study.factors.n_e",
        ),
        Case(
            "study factor level bad value",
            [*ms, *study, "study.factors.n_e.levels=[20,-3]"],
            names="curriculum.n_e",
        ),
        Case(
            "study factor variants=[nope]",
            [*ms, *study, "study.factors.n_e.variants=[nope]"],
            names="study.factors.n_e",
        ),
        Case(
            "study factor without key",
            [*ms, *study, "~study.factors.n_e.key"],
            names="study.factors.n_e",
        ),
        Case("study.factors=abc", [*ms, *study, "study.factors=abc"]),
        Case("calibration.trials=0", [*ms, *cal, "calibration.trials=0"]),
        Case("calibration.trials=-1", [*ms, *cal, "calibration.trials=-1"]),
        Case("calibration.trials=1e12", [*ms, *cal, "calibration.trials=1000000000000"]),
        Case("calibration.trials=nan", [*ms, *cal, "calibration.trials=nan"]),
        Case("calibration.trials=abc", [*ms, *cal, "calibration.trials=abc"]),
        Case("calibration.batch_trials=0", [*ms, *cal, "calibration.batch_trials=0"]),
        Case("calibration.startup_trials=-1", [*ms, *cal, "calibration.startup_trials=-1"]),
        Case("calibration.sampler_seed=abc", [*ms, *cal, "calibration.sampler_seed=abc"]),
        Case("calibration.fit_maps=[]", [*ms, *cal, "calibration.fit_maps=[]"]),
        Case("calibration.fit_maps=[abc]", [*ms, *cal, "calibration.fit_maps=[abc]"]),
        Case("calibration.heldout_maps=[1,1]", [*ms, *cal, "calibration.heldout_maps=[1,1]"]),
        Case("calibration.heldout_tests=0", [*ms, *cal, "calibration.heldout_tests=0"]),
        Case(
            "calibration.heldout_tests=1e12", [*ms, *cal, "calibration.heldout_tests=1000000000000"]
        ),
        Case(
            "calibration space key typo",
            [*ms, *cal, "calibration.space.n_steps.key=fear_field.nsteps"],
            names="calibration.space.n_steps",
        ),
        Case(
            "calibration space choices=[]",
            [*ms, *cal, "calibration.space.n_steps.choices=[]"],
            names="calibration.space.n_steps",
        ),
        Case(
            "calibration space bad choice",
            [*ms, *cal, "calibration.space.n_steps.choices=[100,-5]"],
            names="fear_field.n_steps",
        ),
        # paths given as values
        Case("paths.store=", ["paths.store="]),
        Case("paths.store=a file", ["paths.store={tmp}/afile"], setup=a_file),
        Case("paths.store=/dev/null", ["paths.store=/dev/null"]),
        Case("paths.store under a file", ["paths.store=/dev/null/x"]),
        Case("tracking.root=", ["tracking.root="]),
        Case("tracking.root=a file", ["tracking.root={tmp}/afile"], setup=a_file),
        Case(
            "report.dir=a file (stage=report)",
            ["stage=report", "report.dir={tmp}/afile"],
            setup=a_file,
        ),
        Case("report.dir= (stage=report)", ["stage=report", "report.dir="]),
        Case("report.sweep=nothing", ["stage=report", "report.sweep={tmp}/nothing"]),
        Case("report.sweep=a file", ["stage=report", "report.sweep={tmp}/afile"], setup=a_file),
        Case("report.sweep=latest, none yet", ["stage=report"], names="report.sweep"),
        Case("report.sweep=0123abcd (no such run)", ["stage=report", "report.sweep=0123abcd"]),
        Case("hydra.run.dir under a file", ["hydra.run.dir=/dev/null/x"], names="/dev/null/x"),
        Case("hydra.sweep.dir under a file", [*ms, "hydra.sweep.dir=/dev/null/x"]),
        Case("stage=metrics alone", ["stage=metrics"], names="stage"),
        Case("stage=figures alone", ["stage=figures"], names="stage"),
        # 6. maps that are no map files
        Case("6 env.map=a folder", ["env.map={tmp}/adir"], setup=a_dir),
        Case("6 env.map=/dev/zero", ["env.map=/dev/zero"]),
        Case("6 env.map=a FIFO", ["env.map={tmp}/fifo"], setup=a_fifo, timeout=60),
        Case("env.map=missing", ["env.map={tmp}/none.txt"]),
        Case("env.map=empty file", ["env.map={tmp}/map.txt"], setup=map_text("")),
        Case("env.map=binary", ["env.map={tmp}/map.txt"], setup=map_text("\x00\xff" * 500)),
        Case("env.map=ragged", ["env.map={tmp}/map.txt"], setup=map_text("SFF\nFF\nFFG\n")),
        Case("env.map=no goal", ["env.map={tmp}/map.txt"], setup=map_text("SFF\nFFF\nFFF\n")),
        Case("env.map=bad letters", ["env.map={tmp}/map.txt"], setup=map_text("SXF\nFFF\nFFG\n")),
        Case("env.map=", ["env.map="]),
        Case("env.map=lake12x", ["env.map=lake12x"]),
        Case("env=generated size 1e12", ["env=generated", "env.generator.size=1000000000000"]),
        Case(
            "env=generated holes=0.49 (control)",
            ["stage=map", "env=generated", "env.generator.size=12", "env.generator.holes=0.49"],
            control=True,
        ),
        Case("env.map=generated without generator", ["env.map=generated"], names="env.map"),
        # Hydra's own: a group option that does not exist, a syntax error
        Case("env=nope (no such option)", ["env=nope"], names="env"),
        Case("tests=[ (syntax)", ["tests=["], names="tests"),
    ]
    faults = [
        # 5. the MLflow database
        Case(
            "F mlflow.db 0 bytes (control)",
            [],
            setup=db_file(lambda p: p.write_bytes(b"")),
            control=True,
            check=said("is empty"),
            timeout=240,
        ),
        Case("F mlflow.db truncated", [], setup=db_file(truncated_db), names="mlflow.db"),
        Case(
            "F mlflow.db text",
            [],
            setup=db_file(lambda p: p.write_text("hello\n" * 100)),
            names="mlflow.db",
        ),
        Case("F mlflow.db a folder", [], setup=db_file(lambda p: p.mkdir()), names="mlflow.db"),
        # 5. disk full, read-only
        Case(
            "F store on a full disk",
            ["paths.store={tmp}/full"],
            setup=mounted("full", "size=64k", fill=True),
            names="{tmp}/full",
        ),
        Case(
            "F mlflow on a full disk",
            ["tracking.root={tmp}/full"],
            setup=mounted("full", "size=64k", fill=True),
            names="{tmp}/full",
        ),
        Case(
            "F sweep folder on a full disk",
            [*ms, "hydra.sweep.dir={tmp}/full/s"],
            setup=mounted("full", "size=64k", fill=True),
            names="{tmp}/full",
        ),
        Case(
            "F report.dir on a full disk",
            [*ms, "report.dir={tmp}/full"],
            setup=mounted("full", "size=64k", fill=True),
            names="{tmp}/full",
            timeout=240,
        ),
        Case("F store read-only", ["paths.store={tmp}/ro"], setup=mounted("ro", "ro,size=64k")),
        Case(
            "F store read-only, env=generated",
            ["env=generated", "env.generator.size=12", "paths.store={tmp}/ro"],
            setup=mounted("ro", "ro,size=64k"),
            names="paths.store",
        ),
        Case("F mlflow read-only", ["tracking.root={tmp}/ro"], setup=mounted("ro", "ro,size=64k")),
        Case(
            "F working folder's outputs read-only",
            ["hydra.run.dir={tmp}/ro/out"],
            setup=mounted("ro", "ro,size=64k"),
            names="{tmp}/ro",
        ),
        # 4. the environment
        Case("F FFREPRO_STORE= (empty)", [], env={"FFREPRO_STORE": ""}, names="FFREPRO_STORE"),
        Case("F FFREPRO_MLFLOW= (empty)", [], env={"FFREPRO_MLFLOW": ""}, names="FFREPRO_MLFLOW"),
        Case(
            "F FFREPRO_STORE a file",
            [],
            env={"FFREPRO_STORE": "{tmp}/afile"},
            setup=a_file,
            names="FFREPRO_STORE",
        ),
        # 3. and 5. tracking servers
        Case(
            "F tracking URI, nothing listening",
            [],
            setup=closed_port,
            names="MLFLOW_TRACKING_URI",
            within=30,
        ),
        Case(
            "F tracking URI answers HTML 404",
            [],
            setup=server("404"),
            names="MLFLOW_TRACKING_URI",
            within=30,
        ),
        Case(
            "F tracking URI stalls its API",
            [],
            setup=server("stall"),
            names="MLFLOW_TRACKING_URI",
            within=30,
        ),
        Case(
            "F tracking URI answers 500",
            [],
            setup=server("500"),
            names="MLFLOW_TRACKING_URI",
            within=30,
        ),
        Case(
            "F tracking URI stalls (multirun)",
            [*ms],
            setup=server("stall"),
            names="MLFLOW_TRACKING_URI",
            within=30,
        ),
        Case(
            "F tracking URI foo://",
            [],
            env={"MLFLOW_TRACKING_URI": "foo://bar"},
            names="MLFLOW_TRACKING_URI",
        ),
        Case(
            "F tracking URI sqlite under a file",
            [],
            env={"MLFLOW_TRACKING_URI": "sqlite:////dev/null/x.db"},
            names="/dev/null/x.db",
        ),
        Case(
            "F tracking URI file: under a file",
            [],
            env={"MLFLOW_TRACKING_URI": "file:///dev/null/x"},
            names="MLFLOW_TRACKING_URI",
        ),
        Case(
            "F MLFLOW_HTTP_REQUEST_TIMEOUT=abc",
            [],
            setup=server("stall"),
            env={"MLFLOW_HTTP_REQUEST_TIMEOUT": "abc"},
            names="MLFLOW_",
            within=30,
        ),
        # 7. a user's sqlite:/// URI: entries linked, not copied
        Case(
            "F 7 sqlite URI links entries (control)",
            [],
            env={"MLFLOW_TRACKING_URI": "sqlite:///{tmp}/work/user.db"},
            control=True,
            check=linked,
            timeout=240,
        ),
        # 2./5. a damaged store entry: named, set aside, computed again
        Case(
            "F damaged store entry (control)",
            ["stage=pretrain"],
            setup=damaged_entry,
            control=True,
            check=said(".corrupt"),
            timeout=240,
        ),
        # 1. a link out of report.dir
        Case(
            "F report.name through a link out",
            ["stage=report", "report.name=out/x"],
            setup=link_out,
            names="report.name",
        ),
        Case(
            "F report.name through a link out (multirun)",
            ["-m", "report.name=out/x"],
            setup=link_out,
            names="report.name",
        ),
    ]
    for case in cases:  # the study and the calibration run their own small grids
        if any(a.startswith("experiment=") for a in case.args):
            case.base = []
    cases.append(
        Case("calibration with one variant", [*ms, *cal, "agent=shielded"], base=[], names="agent")
    )
    return cases + faults


def catalogue() -> list[Case]:
    return generated() + hand()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=2, help="cases at a time (at most 2)")
    parser.add_argument("--only", help="only the cases whose name matches (fnmatch, *x*)")
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds a case may take")
    parser.add_argument("--list", action="store_true", help="list the cases and stop")
    args = parser.parse_args(argv)
    cases = catalogue()
    if args.only:
        cases = [c for c in cases if fnmatch.fnmatch(c.name, f"*{args.only}*")]
    if args.list:
        print("\n".join(c.name for c in cases))
        print(f"{len(cases)} cases")
        return 0
    started = time.perf_counter()
    outcomes = []
    with ThreadPoolExecutor(max(1, min(args.jobs, 2))) as pool:
        for outcome in pool.map(lambda c: attempt(c, args.timeout), cases):
            outcomes.append(outcome)
            print(f"{outcome.kind:10s} {outcome.seconds:6.1f}s  {outcome.case.name[:60]:60s}  "
                  f"{outcome.message[:240]}", flush=True)  # fmt: skip
    totals = Counter(o.kind for o in outcomes)
    print(f"\n{len(outcomes)} cases in {time.perf_counter() - started:.0f} s: "
          + ", ".join(f"{totals[k]} {k}" for k in
                      ("refused", "accepted", "traceback", "silent", "hang", "unclear", "broken",
                       "error", "skipped")))  # fmt: skip
    return 1 if any(totals[k] for k in FAILURES) else 0


if __name__ == "__main__":
    sys.exit(main())
