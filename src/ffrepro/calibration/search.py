"""The calibration search: Optuna's ask/tell over ``calibration.space``, each trial's jobs run by
the configured Hydra launcher (the parallel one here, submitit on a cluster).

A trial is one reading: all four variants, both curricula, on every map of
``calibration.fit_maps`` (``env.generator.seed``), scored by :mod:`.objective`. The first trial
is the method's reading (every entry's ``default``). The Optuna study lives in SQLite in the
result store (``<store>/calibration/<study_name>.db``), so the same command again continues it:
trials a stopped search left unfinished end FAIL and their readings are asked again first, and
only COMPLETE trials count towards ``calibration.trials``. Their jobs' pretraining and runtime
results come from the store, so a trial run again, or one that changes only runtime keys, does not
pretrain again. One search per study name at a time.

The sampler is Optuna's TPE (``TPESampler(seed=calibration.sampler_seed,
n_startup_trials=calibration.startup_trials, constant_liar=True)``: the first trials are drawn at
random, then each is proposed from the ones done; ``calibration.batch_trials`` are asked at a
time, the liar keeping them apart). Its draws are reproducible for an uninterrupted search; a
resumed one continues from the trials stored, with a fresh sampler state.

Then the held-out check: the method's reading and the best one, on ``calibration.heldout_maps``
(generated seeds, or ``lake100``, the shipped map), which no trial saw. ``calibration.json`` in
the sweep's folder holds it all for the report (:mod:`.report`).
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ffrepro.calibration import objective, space
from ffrepro.config import MOST, declared_keys, inside, unsafe_name
from ffrepro.store import write_text

OUTCOME = "calibration.json"  # in the sweep's folder: the search's trials and held-out check
LAKE100 = "lake100"  # a held-out map that is the shipped lake, not a generated one

SEARCH_IS = "the calibration searches its config's calibration.space"  # (a sweep given)
_ABSENT = object()
MOST_TRIALS = 10_000  # trials, a batch of them, TPE's random ones: far above any search's


class CalibrationError(ValueError):
    """A calibration section that cannot be searched; the message names the key."""


def check(cal: DictConfig) -> list[space.Reading]:
    """The readings, after the section's own checks (one line naming the key)."""
    seed = cal.get("sampler_seed")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise CalibrationError(f"calibration.sampler_seed={seed!r}: must be an integer >= 0")
    for key in ("trials", "batch_trials", "startup_trials"):
        if not _count(cal.get(key)):
            raise CalibrationError(f"calibration.{key}={cal.get(key)!r}: must be an integer in "
                                   f"[1, {MOST_TRIALS}]")
    for key in ("fit_maps", "heldout_maps"):
        maps = list(cal.get(key) or ())
        if not maps:
            raise CalibrationError(f"calibration.{key}: give at least one map")
        if len({str(m) for m in maps}) != len(maps):
            raise CalibrationError(f"calibration.{key}: a map is given twice")
        for m in maps:
            if str(m) != LAKE100 and (isinstance(m, bool) or not isinstance(m, int)):
                raise CalibrationError(f"calibration.{key}: {m!r} is neither a generator seed "
                                       f"(an integer) nor {LAKE100}")  # fmt: skip
    name = str(cal.get("study_name"))  # (its SQLite file's: <store>/calibration/<name>.db)
    why = unsafe_name(name) or (None if Path(name).name else "must name a file (a/b nests)")
    if why is not None:
        raise CalibrationError(f"calibration.study_name={cal.get('study_name')!r}: {why}")
    tests = cal.get("heldout_tests")
    if tests is not None and not _count(tests, MOST["tests"]):
        raise CalibrationError(f"calibration.heldout_tests={tests!r}: must be an integer in "
                               f"[1, {MOST['tests']}], or null (the trials' tests)")  # fmt: skip
    shared = {str(m) for m in cal.fit_maps} & {str(m) for m in cal.heldout_maps}
    if shared:
        raise CalibrationError(f"calibration.heldout_maps: {sorted(shared)} also fitted "
                               "(calibration.fit_maps): a held-out map is one no trial saw")
    try:
        return space.readings(cal.space)
    except space.SpaceError as err:
        raise CalibrationError(str(err)) from None


def storage(config: DictConfig) -> str:
    """The Optuna study's SQLite URI, ``<store>/calibration/<study_name>.db``, never outside
    ``<store>/calibration`` (a name through a link out: :class:`~ffrepro.config.ConfigError`)."""
    folder = Path(str(config.paths.store)).expanduser() / "calibration"
    path = inside(folder, str(config.calibration.study_name), "calibration.study_name")
    path.parent.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{path}.db"


def _count(value, most: int = MOST_TRIALS) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 1 <= value <= most


def check_defaults(config: DictConfig, readings: list[space.Reading]) -> None:
    """A reading of one key must default to the config's value: the first trial is the
    method's reading."""
    for r in readings:
        if r.kind == "options" or not r.override.endswith("={value}"):
            continue
        key = r.override.removesuffix("={value}")
        value = OmegaConf.select(config, key, default=_ABSENT)
        if value is _ABSENT and key not in declared_keys():
            raise CalibrationError(f"calibration.space.{r.name}.key={key}: no such config key "
                                   "(a typo?)")  # fmt: skip
        if value is not None and space.text(value) != space.text(r.default):
            raise CalibrationError(
                f"calibration.space.{r.name}.default={space.text(r.default)}: the config has "
                f"{key}={space.text(value)}; the first trial is the method's reading")


def check_variants(config: DictConfig) -> None:
    missing = sorted(set(objective.TABLE2) - set(config.agent.variants))
    if missing:
        raise CalibrationError("agent.variants: a calibration trial runs all four of Table 2 "
                               f"(agent=all); missing {', '.join(missing)}")  # fmt: skip


def map_overrides(m, reading: list[str]) -> list[str]:
    """The job's map: a generated seed, or the shipped lake (whose job takes no generator
    settings: a hole-fraction reading is about the generated maps)."""
    if str(m) == LAKE100:
        return ["env=lake100", *(o for o in reading if not o.startswith("env.generator."))]
    return [f"env.generator.seed={m}", *reading]


def heldout_fixed(fixed: list[str], tests: int | None) -> list[str]:
    """The held-out jobs' fixed overrides: the trials', with ``tests`` instead of theirs (None:
    the same)."""
    if tests is None:
        return fixed
    return [*(o for o in fixed if not o.lstrip("+~").startswith("tests=")), f"tests={tests}"]


def jobs_of(readings: list[space.Reading], params: dict, maps, labels: list[str],
            fixed: list[str]) -> list[list[str]]:  # fmt: skip
    """A reading's jobs: every map, both curricula."""
    return [[*fixed, *map_overrides(m, space.overrides(readings, params, c)), f"curriculum={c}",
             *labels] for m in maps for c in objective.CURRICULA]  # fmt: skip


def candidate_jobs(readings: list[space.Reading], maps, fixed: list[str]) -> list[list[str]]:
    """A job at each reading's every choice (a range's ends), the others at their defaults, on
    the first of ``maps``: what :func:`ffrepro.robustness.grid.check_jobs` validates."""
    defaults, out = space.defaults(readings), []
    for r in readings:
        for value in r.values if r.kind in ("choices", "options") else r.values[:2]:
            out += jobs_of(readings, defaults | {r.name: value}, maps[:1], [], fixed)
    return out


def scored(summaries: list[dict]) -> dict:
    """What a set of jobs scores: per-cell counts and log ratios, the distance, §8.2's shares."""
    counts = objective.cells(summaries)
    ratios = objective.log_ratios(counts)
    shares = objective.exploration_shares(summaries)
    return {
        "distance": objective.distance(ratios),
        "cells": {f"{v}/{c}": list(kn) for (v, c), kn in counts.items()},
        "log_ratios": {f"{v}/{c}": r for (v, c), r in ratios.items()},
        "exploration_share": shares,
        "share_distance": objective.share_distance(shares),
    }


def _summary(result, sweep_dir: Path) -> tuple[Path, dict]:
    _ = result.return_value  # (raises the job's exception when it failed)
    folder = Path(str(result.hydra_cfg.hydra.runtime.output_dir))
    if not folder.is_absolute():
        folder = sweep_dir / folder.name
    return folder, json.loads((folder / "summary.json").read_text())


def _verdicts(folders: list[Path], metrics_cfg) -> dict[str, str]:
    from ffrepro.report.jobs import load_folders
    from ffrepro.robustness.verdicts import judge

    return {k: v.verdict for k, v in judge(load_folders(folders), metrics_cfg).items()}


def progress_line(done: int, total: int, best: tuple[int, float] | None, elapsed: float,
                  done_here: int) -> str:  # fmt: skip
    """``calibration: 12 of 80 trials done in 5 min 03 s, best 0.412 (trial 7), about 28 min
    40 s left`` (the time left from the trials this run finished)."""
    from ffrepro.robustness.callback import duration

    line = f"calibration: {done} of {total} trials done in {duration(elapsed)}"
    if best is not None:
        line += f", best {best[1]:.3f} (trial {best[0]})"
    if 0 < done_here and done < total:
        line += f", about {duration(elapsed / done_here * (total - done))} left"
    return line


class Search:
    """One run of the search in a sweep folder: the study, the launcher, MLflow's runs."""

    def __init__(self, config: DictConfig, launcher, fixed: list[str]):
        self.config, self.launcher, self.fixed = config, launcher, fixed
        self.cal = config.calibration
        self.readings = check(self.cal)
        check_defaults(config, self.readings)
        check_variants(config)
        self.sweep_dir = Path(str(config.hydra.sweep.dir))
        self.next_job = 0
        self.started = time.time()
        self.trial_runs: dict[int, str] = {}  # trial number -> its MLflow run
        self.parent: tuple[str, str] | None | bool = False  # (:meth:`_parent`; False: not yet)

    # --- the Optuna study ---

    def open(self):
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        sampler = optuna.samplers.TPESampler(
            seed=self.cal.sampler_seed, n_startup_trials=self.cal.startup_trials,
            constant_liar=True,
        )  # fmt: skip
        study = optuna.create_study(study_name=str(self.cal.study_name),
                                    storage=storage(self.config), sampler=sampler,
                                    direction="minimize", load_if_exists=True)  # fmt: skip
        known = {r.name for r in self.readings}
        stored = study.user_attrs.get("space")
        if stored is not None and set(stored) != known:
            raise CalibrationError(
                f"calibration.study_name={self.cal.study_name}: that study searched "
                f"{', '.join(sorted(stored))}, this space is {', '.join(sorted(known))}: name a "
                "new study (calibration.study_name=...) or restore the space")  # fmt: skip
        study.set_user_attr("space", sorted(known))
        if not study.trials:
            study.enqueue_trial(space.defaults(self.readings))
        self.recover(study)
        return study

    @staticmethod
    def recover(study) -> None:
        """Trials a stopped search left RUNNING end FAIL; every failed reading not asked again
        yet is queued to run first (its jobs' results are mostly in the store)."""
        from optuna.trial import TrialState

        for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            study.tell(t.number, state=TrialState.FAIL)
        requeued = set(study.user_attrs.get("requeued", []))
        for t in study.get_trials(deepcopy=False, states=(TrialState.FAIL,)):
            if t.number not in requeued:
                study.enqueue_trial(t.params)
                requeued.add(t.number)
        study.set_user_attr("requeued", sorted(requeued))

    def repeated(self, study, trial) -> bool:
        """A reading the sampler proposes again is scored as before (``repeat_of``), without
        running its jobs: they would give the same numbers."""
        from optuna.trial import TrialState

        for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
            if t.params == trial.params:
                for key, value in t.user_attrs.items():
                    trial.set_user_attr(key, value)
                trial.set_user_attr("repeat_of", t.number)
                study.tell(trial, t.value)
                self.log_trial(trial.number, trial.params, t.user_attrs)
                return True
        return False

    # --- running readings ---

    def launch(self, jobs: list[list[str]]) -> list[tuple[Path, dict]]:
        results = self.launcher.launch(jobs, initial_job_idx=self.next_job)
        self.next_job += len(jobs)
        return [_summary(r, self.sweep_dir) for r in results]

    def trials(self, study) -> None:
        from optuna.trial import TrialState

        distributions = {r.name: r.distribution() for r in self.readings}
        per_trial = len(self.cal.fit_maps) * len(objective.CURRICULA)
        done_here = 0
        while (done := complete(study)) < self.cal.trials:
            batch = min(self.cal.batch_trials, self.cal.trials - done)
            asked = [study.ask(distributions) for _ in range(batch)]
            asked = [t for t in asked if not self.repeated(study, t)]
            jobs = [job for t in asked for job in jobs_of(
                self.readings, t.params, self.cal.fit_maps,
                [f"calibration.trial={t.number}", "calibration.part=fit"], self.fixed)]
            try:
                outcomes = self.launch(jobs) if jobs else []
            except BaseException:
                for t in asked:  # asked again first by the next run (Search.recover)
                    study.tell(t.number, state=TrialState.FAIL)
                raise
            for i, t in enumerate(asked):
                mine = outcomes[i * per_trial:(i + 1) * per_trial]
                result = scored([s for _, s in mine])
                result["verdicts"] = _verdicts([f for f, _ in mine], self.config.metrics)
                result["folders"] = [str(f) for f, _ in mine]
                for key, value in result.items():
                    t.set_user_attr(key, value)
                study.tell(t, result["distance"])
                self.log_trial(t.number, t.params, result)
            done_here += len(asked)
            best = study.best_trial
            self.log_best(study)
            print(progress_line(complete(study), self.cal.trials, (best.number, best.value),
                                time.time() - self.started, done_here), flush=True)  # fmt: skip

    def heldout(self, best_params: dict) -> dict:
        """The method's reading and the best one on the held-out maps: pooled, and per map."""
        readings = {"defaults": space.defaults(self.readings), "best": best_params}
        fixed = heldout_fixed(self.fixed, self.cal.get("heldout_tests"))
        jobs, owners = [], []
        for name, params in readings.items():
            for m in self.cal.heldout_maps:
                jobs += jobs_of(self.readings, params, [m], [f"calibration.part=heldout_{name}"],
                                fixed)  # fmt: skip
                owners += [(name, str(m))] * len(objective.CURRICULA)
        print(f"calibration: held-out check, {len(jobs)} jobs of {self.heldout_tests()} tests on "
              f"maps {', '.join(map(str, self.cal.heldout_maps))}", flush=True)  # fmt: skip
        outcomes = self.launch(jobs)
        out = {}
        for name in readings:
            mine = [o for o, owner in zip(outcomes, owners, strict=True) if owner[0] == name]
            out[name] = scored([s for _, s in mine])
            out[name]["verdicts"] = _verdicts([f for f, _ in mine], self.config.metrics)
            out[name]["per_map"] = {
                str(m): scored([s for (_, s), owner in zip(outcomes, owners, strict=True)
                                if owner == (name, str(m))])
                for m in self.cal.heldout_maps
            }  # fmt: skip
        return out

    def heldout_tests(self) -> int:
        tests = self.cal.get("heldout_tests")
        return int(self.config.tests if tests is None else tests)

    # --- MLflow: a child run per trial, the best so far on the parent ---

    def _parent(self) -> tuple[str, str] | None:
        """``(experiment id, the sweep's parent run id)``, looked up once (None: no parent run,
        as when the sweep callback is not ffrepro's)."""
        if self.parent is False:
            from ffrepro.tracking import runs

            run_id = runs.parent_run_id(self.sweep_dir)
            self.parent = None if run_id is None else (runs.setup(self.config.tracking), run_id)
        return self.parent

    def log_trial(self, number: int, params: dict, result: dict) -> None:
        from ffrepro.tracking import records, runs

        found = self._parent()
        if found is None:
            return
        metrics = {"distance": result["distance"], "share_distance": result["share_distance"]}
        metrics |= {f"log_ratio/{k}": v for k, v in result["log_ratios"].items()}
        tags = {"kind": "calibration_trial", "trial": str(number)}
        tags |= {f"claim/{k}": v for k, v in result["verdicts"].items()}
        logged = records.Logged(params={k: str(v) for k, v in params.items()}, metrics=metrics)
        run_id = runs.finished_run(found[0], f"trial {number}", found[1], logged, tags)
        self.trial_runs[number] = run_id

    def log_best(self, study) -> None:
        from ffrepro.tracking import records, runs

        found = self._parent()
        if found is None:
            return
        best = study.best_trial
        series = {"best_distance": ([len(study.trials) - 1], [best.value])}
        tags = {"best/trial": best.number, "best/distance": best.value}
        tags |= {f"best/{k}": v for k, v in best.params.items()}
        runs.log(found[1], records.Logged(series=series, tags=tags))

    def tag_best(self, number: int) -> None:
        from ffrepro.tracking import records, runs

        if number in self.trial_runs:
            runs.log(self.trial_runs[number], records.Logged(tags={"best": "true"}))

    # --- the whole search ---

    def run(self) -> Path:
        from optuna.trial import TrialState

        study = self.open()
        self.trials(study)
        best = study.best_trial
        self.tag_best(best.number)
        heldout = self.heldout(best.params)
        complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        defaults = space.defaults(self.readings)
        fitted_defaults = next((t for t in complete if t.params == defaults), None)
        outcome = {
            "study_name": str(self.cal.study_name),
            "storage": storage(self.config),
            "sampler": f"TPESampler(seed={self.cal.sampler_seed}, "
                       f"n_startup_trials={self.cal.startup_trials}, constant_liar=True)",
            "space": OmegaConf.to_container(self.cal.space, resolve=True),
            "readings": {r.name: (r.overrides(best.params[r.name]), r.curricula == ("on",))
                         for r in self.readings},
            "default_readings": {r.name: r.overrides(r.default) for r in self.readings},
            "fit_maps": list(self.cal.fit_maps),
            "heldout_maps": [str(m) for m in self.cal.heldout_maps],
            "tests": int(self.config.tests),
            "heldout_tests": self.heldout_tests(),
            "trials": [_trial_row(t) for t in study.get_trials(deepcopy=False)],
            "best": _trial_row(best),
            "fitted_defaults": None if fitted_defaults is None else _trial_row(fitted_defaults),
            "heldout": heldout,
            "importances": importances(study),
            "wall_s": time.time() - self.started,
        }
        return write_text(self.sweep_dir / OUTCOME, json.dumps(outcome, indent=1, default=_json))


def complete(study) -> int:
    """The trials that count: COMPLETE ones (a failed or interrupted one is asked again)."""
    from optuna.trial import TrialState

    return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))


def _json(value):
    return None if isinstance(value, float) and math.isnan(value) else str(value)


def _trial_row(t) -> dict:
    return {"number": t.number, "state": t.state.name, "value": t.value, "params": t.params,
            **{k: v for k, v in t.user_attrs.items() if k != "folders"}}  # fmt: skip


def importances(study) -> dict[str, float] | None:
    """Optuna's fANOVA importances of the readings (None with too few trials, or none varying)."""
    import optuna
    from optuna.importance import FanovaImportanceEvaluator

    try:
        found = optuna.importance.get_param_importances(
            study, evaluator=FanovaImportanceEvaluator(seed=0))
    except (ValueError, RuntimeError) as err:  # (too few complete trials, no variance)
        print(f"calibration: no parameter importances ({err})", file=sys.stderr)
        return None
    return {k: float(v) for k, v in found.items()}
