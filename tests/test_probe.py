"""The hostile probe (tests/probe/hostile.py, issue 24): its classifier on hand-made outputs, and a
few of its cases end to end, so that the probe stays runnable."""

from concurrent.futures import ThreadPoolExecutor

import pytest

from probe import hostile

MLFLOW = "2026/12/24 22:47:00 INFO mlflow.store.db.utils: Creating initial MLflow database tables\n"
REFUSAL = "ffrepro: invalid config: tests=-1: must be an integer >= 1\n"
TRACEBACK = (
    "Traceback (most recent call last):\n"
    '  File "x.py", line 1, in <module>\n'
    "    raise ValueError('boom')\n"
    "ValueError: boom\n"
)


@pytest.mark.parametrize("code, stderr, names, control, kind, line", [
    (2, MLFLOW + REFUSAL, "tests", False, "refused", REFUSAL.strip()),
    (2, MLFLOW + REFUSAL * 2, "tests", False, "refused", REFUSAL.strip()),  # once per job
    (1, TRACEBACK, "tests", False, "traceback", "ValueError: boom"),
    (1, TRACEBACK + REFUSAL, "tests", False, "traceback", REFUSAL.strip()),
    (0, "", "tests", False, "silent", ""),
    (0, "warning: x\n", "tests", True, "accepted", "warning: x"),
    (None, "started\n", "tests", False, "hang", "started"),
    (2, REFUSAL, "seed", False, "unclear", "does not name seed: " + REFUSAL.strip()),
    (1, "In 'config': Could not find 'env/nope'\n\nSet HYDRA_FULL_ERROR=1\n", "env", False,
     "unclear", "Set HYDRA_FULL_ERROR=1"),
    (2, "the cause\n" + REFUSAL, "tests", False, "unclear", "2 lines: the cause ... "
     + REFUSAL.strip()),
    (2, REFUSAL, "tests", True, "broken", REFUSAL.strip()),
])  # fmt: skip
def test_the_classifier_tells_a_refusal_from_a_traceback_an_acceptance_and_a_hang(
    code, stderr, names, control, kind, line
):
    assert hostile.classify(code, "", stderr, names, control) == (kind, line)


def test_a_traceback_on_stdout_counts_too():
    assert hostile.classify(1, TRACEBACK, REFUSAL, "tests")[0] == "traceback"


def test_the_command_drops_the_base_keys_a_case_sets():
    case = hostile.Case("x", ["-m", "tests=3", "+qlearning.alpah=1"])
    args = hostile.command(case, [])
    assert args[args.index("ffrepro") + 1] == "-m"
    assert "tests=1" not in args and args[-2:] == ["tests=3", "+qlearning.alpah=1"]
    assert "experiment=smoke" in args


#: One of each kind: a generated bad value, a traversal, a hang, a boolean, a map path, a study's
#: grid, a setting that is a file, an empty environment variable, a damaged database, a server.
SUBSET = ["tests='-1'", "1 report.name=../../escape", "3 tests=10**12",
          "4 curriculum.enabled=maybe", "6 env.map=/dev/zero", "6 study.maps=[1,1]",
          "paths.store=a file", "F FFREPRO_STORE= (empty)", "F mlflow.db truncated",
          "F tracking URI answers HTML 404"]  # fmt: skip


@pytest.mark.slow
def test_a_representative_subset_of_the_probe_is_refused_in_one_line():
    cases = {c.name: c for c in hostile.catalogue()}
    with ThreadPoolExecutor(2) as pool:
        outcomes = list(pool.map(lambda name: hostile.run(cases[name], 60), SUBSET))
    assert [(o.case.name, o.kind) for o in outcomes] == [(n, "refused") for n in SUBSET], [
        o.message for o in outcomes
    ]
