"""The calibration's report (``reports/calibration/``), from the search's ``calibration.json``.

- ``summary.md``: the verdict first (how close the best reading gets on held-out maps, against
  the defaults), then per cell the paper, ours at the defaults and at the best reading on the
  fitted and the held-out maps; the best reading as overrides; the parameter importances
  (fANOVA); the claims' verdicts under both readings; the implied counts (each cell's k and N);
- ``trials.csv``: every trial's reading, distance, per-cell log ratios and state;
- ``reading/best.yaml``: the best reading as a config a user runs
  (``python -m ffrepro --config-dir reports/calibration -m agent=all curriculum=on,off
  +reading=best``);
- ``calibration.png``: the distance per trial with the best so far, and per cell ours against
  the paper's (log scale) at the defaults and at the best, on the held-out maps;
- ``README.md`` and ``run.json``: command, commit, date, wall time, trials, sampler, maps.
"""

from __future__ import annotations

import json
import math
import sys
from datetime import UTC, datetime
from pathlib import Path

from omegaconf import DictConfig

from ffrepro import WITH_CL
from ffrepro.agents.variants import variant_label
from ffrepro.calibration.objective import CURRICULA
from ffrepro.report.paper import TABLE2
from ffrepro.store import folder_replaced, write_text, write_via_temporary

COLUMN = {"off": "W/o CL", "on": "W/ CL"}
OFF_BY = 3.0  # a cell "still off" is more than this factor from the paper's


def factor(distance: float) -> float:
    """The mean factor a distance (mean |log10|) stands for."""
    return 10.0 ** distance


def cell_keys() -> list[str]:
    return [f"{v}/{c}" for v in TABLE2 for c in CURRICULA]


def paper_value(key: str) -> float:
    variant, curriculum = key.split("/")
    return TABLE2[variant][CURRICULA.index(curriculum)]


def ours(scored: dict | None, key: str) -> float:
    """Our cell's percentage from its log ratio (NaN where it is missing)."""
    if not scored or key not in scored["log_ratios"]:
        return math.nan
    return paper_value(key) * 10.0 ** scored["log_ratios"][key]


def implied_count(paper_pct: float, max_k: int = 10_000) -> tuple[int, int]:
    """The smallest whole k (and N = 100 k / p) for which the paper's printed percentage p is
    100 k / N with a whole N, to the precision p is printed with."""
    digits = repr(paper_pct)
    mantissa = digits.split("e")[0]
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    exponent = int(digits.split("e")[1]) if "e" in digits else 0
    half_unit = 0.5 * 10.0 ** (exponent - decimals)  # p is printed to within this
    for k in range(1, max_k + 1):
        low, high = 100 * k / (paper_pct + half_unit), 100 * k / (paper_pct - half_unit)
        if math.floor(high) >= math.ceil(low):  # a whole N in [low, high]
            n = round(100 * k / paper_pct)
            return k, min(max(n, math.ceil(low)), math.floor(high))
    return 0, 0


def _fmt(value: float) -> str:
    return "—" if value is None or math.isnan(value) else f"{value:.4g}"


def verdict_line(outcome: dict) -> list[str]:
    held = outcome["heldout"]
    best_f, default_f = factor(held["best"]["distance"]), factor(held["defaults"]["distance"])
    off = [key for key in cell_keys()
           if abs(held["best"]["log_ratios"][key]) > math.log10(OFF_BY)]  # fmt: skip
    offs = ", ".join(f"{variant_label(k.split('/')[0])} {COLUMN[k.split('/')[1]]} "
                     f"({factor(held['best']['log_ratios'][k]):.3g}x)"
                     for k in off) or "none"  # fmt: skip
    fitted = outcome["best"]["distance"]
    holds = held["best"]["distance"] <= fitted + math.log10(1.5)
    return [
        f"**The closest reading found is within a mean factor of {best_f:.3g} of the paper's "
        f"Table 2 on held-out maps ({default_f:.3g} at the defaults); cells still off by more "
        f"than {OFF_BY:g}x: {offs}.**",
        "",
        f"On the maps it was fitted on it is within {factor(fitted):.3g}"
        + ("" if outcome.get("fitted_defaults") is None else
           f" ({factor(outcome['fitted_defaults']['distance']):.3g} at the defaults)")
        + (". The fit holds on the held-out maps." if holds else
           ". **The fit holds only on its own maps**: on the held-out maps it is more than 1.5x "
           "further off."),
    ]  # fmt: skip


def cell_rows(outcome: dict) -> list[dict]:
    held, fitted = outcome["heldout"], outcome.get("fitted_defaults")
    rows = []
    for key in cell_keys():
        rows.append({
            "cell": key, "paper": paper_value(key),
            "defaults_fitted": ours(fitted, key), "best_fitted": ours(outcome["best"], key),
            "defaults_heldout": ours(held["defaults"], key),
            "best_heldout": ours(held["best"], key),
        })  # fmt: skip
    return rows


def write_summary(out: Path, outcome: dict, info: dict) -> Path:
    held = outcome["heldout"]
    lines = ["# Calibration: how close can a reading of the paper get to its Table 2?", "",
             *verdict_line(outcome), "",
             f"{len(info['complete'])} trials ({info['sampler']}), each all four variants in "
             f"both curricula with {outcome['tests']} tests on the fitted maps "
             f"{outcome['fit_maps']} (`env.generator.seed`); held out: "
             f"{', '.join(outcome['heldout_maps'])} "
             f"({info['heldout_tests']} tests a job). Distance: the mean "
             "over Table 2's 8 cells of |log10(ours / paper)|, ours pooled over the maps as "
             "100 k / N (k unsafe states in N steps; a cell with none counts half a state). A "
             "distance d is a mean factor 10^d.", "",
             "## Per cell (unsafe states, % of performed steps)", "",
             "| cell | paper | defaults, fitted | best, fitted | defaults, held out | "
             "best, held out |", "|---|---|---|---|---|---|"]  # fmt: skip
    for r in cell_rows(outcome):
        v, c = r["cell"].split("/")
        lines.append(f"| {variant_label(v)} {COLUMN[c]} | {_fmt(r['paper'])} | "
                     f"{_fmt(r['defaults_fitted'])} | {_fmt(r['best_fitted'])} | "
                     f"{_fmt(r['defaults_heldout'])} | {_fmt(r['best_heldout'])} |")  # fmt: skip
    lines += ["", "## The best reading", "",
              f"Trial {outcome['best']['number']}, distance {outcome['best']['distance']:.3f} "
              f"fitted, {held['best']['distance']:.3f} held out. As overrides:", "",
              "```", " ".join(o for os_, _ in outcome["readings"].values() for o in os_) or
              "(the defaults)", "```", "",
              "(A reading marked for the curriculum only applies to the curriculum-on jobs: "
              f"{', '.join(k for k, (_, cl) in outcome['readings'].items() if cl) or 'none'}.)",
              "",
              "Or: `python -m ffrepro --config-dir reports/calibration -m agent=all "
              "curriculum=on,off +reading=best`.", "",
              "## Which readings matter (fANOVA importances)", ""]  # fmt: skip
    if outcome.get("importances"):
        lines += ["| reading | importance |", "|---|---|"]
        lines += [f"| `{k}` | {v:.3f} |" for k, v in outcome["importances"].items()]
    else:
        lines.append("Not computed (too few trials, or no reading varied).")
    lines += ["", "## The claims on the held-out maps", "",
              "| claim | defaults | best reading |", "|---|---|---|"]
    for claim in sorted(set(held["defaults"]["verdicts"]) | set(held["best"]["verdicts"])):
        lines.append(f"| {claim} | {held['defaults']['verdicts'].get(claim, '—')} | "
                     f"{held['best']['verdicts'].get(claim, '—')} |")  # fmt: skip
    lines += ["", "## The implied counts", "",
              "Table 2 is 100 k / N for whole k and N: the smallest k whose N is whole at the "
              "printed precision, against ours under the best reading on the held-out maps "
              "(k and N summed over them; k at the paper's rate = p N / 100).", "",
              "| cell | paper % | smallest k | its N | our N | our k | k at the paper's rate |",
              "|---|---|---|---|---|---|---|"]  # fmt: skip
    for key in cell_keys():
        p = paper_value(key)
        k, n = implied_count(p)
        our_k, our_n = held["best"]["cells"][key]
        at_paper = p * our_n / 100
        lines.append(f"| {key} | {p:.9g} | {k} | {n:,} | {our_n:,} | {our_k} | "
                     f"{at_paper:.2f} |")  # fmt: skip
    lines += ["", "A cell whose smallest k is 1 fits any N = 100 k / p for whole k; the paper's "
              "N is then one of its multiples."]  # fmt: skip
    path = out / "summary.md"
    return write_text(path, "\n".join(lines) + "\n")


def write_trials(out: Path, outcome: dict) -> Path:
    from ffrepro.report.tables import write_csv

    names = list(outcome["space"])
    rows = []
    for t in outcome["trials"]:
        row = {"number": t["number"], "state": t["state"], "distance": t.get("distance"),
               "share_distance": t.get("share_distance")}  # fmt: skip
        row |= {f"param/{k}": t["params"].get(k) for k in names}
        row |= {f"log_ratio/{k}": t.get("log_ratios", {}).get(k) for k in cell_keys()}
        rows.append(row)
    return write_csv(rows, out / "trials.csv", tuple(rows[0]) if rows else ("number",))


def write_reading(out: Path, outcome: dict) -> Path:
    """``reading/best.yaml``: the best reading as a global overlay (``+reading=best`` with
    ``--config-dir reports/calibration``)."""
    from omegaconf import OmegaConf

    overlay = OmegaConf.create()
    for name, (overrides, cl_only) in outcome["readings"].items():
        defaults = dict(o.split("=", 1) for o in outcome["default_readings"][name])
        for o in overrides:
            key, value = o.split("=", 1)
            if cl_only:  # the method's value without the curriculum
                value = f"${{{WITH_CL}:{value},{defaults[key]}}}"
            OmegaConf.update(overlay, key, _value(value), force_add=True)
    path = out / "reading" / "best.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text(path, f"# @package _global_\n# The calibration's best reading (trial "
                      f"{outcome['best']['number']}), from reports/calibration/summary.md.\n"
                      + OmegaConf.to_yaml(overlay))  # fmt: skip


def _value(text: str):
    """An override's value as YAML reads it (``true``, ``0.1``, ``[[0,300],[1,300]]``; an
    interpolation stays a string)."""
    import yaml

    return text if text.startswith("${") else yaml.safe_load(text)


def figure(out: Path, outcome: dict) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [t for t in outcome["trials"] if t["state"] == "COMPLETE"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    x = [t["number"] for t in done]
    y = [t["distance"] for t in done]
    ax1.scatter(x, y, s=12, label="trial")
    best = [min(y[: i + 1]) for i in range(len(y))]
    ax1.step(x, best, where="post", color="C3", label="best so far")
    ax1.set(xlabel="trial", ylabel="mean |log10(ours / paper)|", title="Distance per trial")
    ax1.legend()
    keys = cell_keys()
    paper = [paper_value(k) for k in keys]
    for name, marker in (("defaults", "o"), ("best", "s")):
        ax2.scatter(paper, [ours(outcome["heldout"][name], k) for k in keys], marker=marker,
                    label=f"{name}, held out")  # fmt: skip
    low, high = min(paper) / 30, max(paper) * 30
    ax2.plot([low, high], [low, high], color="grey", lw=0.8)
    ax2.set(xscale="log", yscale="log", xlabel="paper (%)", ylabel="ours (%)",
            title="Table 2's cells, held-out maps")  # fmt: skip
    ax2.legend()
    fig.tight_layout()
    path = write_via_temporary(out / "calibration.png",
                               lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    plt.close(fig)
    return path


def build(outcome_path: Path, out: Path, config: DictConfig) -> list[Path]:
    from ffrepro.tracking import provenance

    commit = provenance.git_commit()  # (before this report's own files make the tree dirty)
    outcome = json.loads(Path(outcome_path).read_text())
    complete = [t for t in outcome["trials"] if t["state"] == "COMPLETE"]
    info = {
        "command": "python -m ffrepro " + " ".join(sys.argv[1:]),
        "commit": commit,
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "wall_s": outcome["wall_s"],
        "trials": len(complete),
        "trials_stored": len(outcome["trials"]),
        "sampler": outcome["sampler"],
        "study": {"name": outcome["study_name"], "storage": outcome["storage"]},
        "tests": outcome["tests"],
        "heldout_tests": outcome.get("heldout_tests", outcome["tests"]),
        "maps_fitted": outcome["fit_maps"],
        "maps_held_out": outcome["heldout_maps"],
        "distance": {"defaults_fitted": (outcome.get("fitted_defaults") or {}).get("distance"),
                     "best_fitted": outcome["best"]["distance"],
                     "defaults_heldout": outcome["heldout"]["defaults"]["distance"],
                     "best_heldout": outcome["heldout"]["best"]["distance"]},
    }  # fmt: skip
    lines = ["# The calibration search", "", "| | |", "|---|---|",
             f"| command | `{info['command']}` |", f"| commit | {info['commit']} |",
             f"| date | {info['date']} |", f"| wall time | {info['wall_s']:.0f} s |",
             f"| trials | {info['trials']} complete ({info['trials_stored']} stored) |",
             f"| sampler | {info['sampler']} |",
             f"| maps | fitted {info['maps_fitted']}, held out {info['maps_held_out']} |",
             f"| tests a job | {info['tests']} fitted, {info['heldout_tests']} held out |", "",
             "Files: `summary.md`, `trials.csv`, `reading/best.yaml`, `calibration.png`, "
             "`run.json`. The search is `conf/experiment/calibration.yaml`; "
             "`ffrepro.calibration` builds this report."]  # fmt: skip
    with folder_replaced(out) as draft:  # (a file put there by hand stays: calibration.json)
        files = [write_summary(draft, outcome, info | {"complete": complete}),
                 write_trials(draft, outcome), write_reading(draft, outcome),
                 figure(draft, outcome), write_text(draft / "README.md", "\n".join(lines) + "\n"),
                 write_text(draft / "run.json", json.dumps(info, indent=1) + "\n")]
    return [out / f.relative_to(draft) for f in files]
