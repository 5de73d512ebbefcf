"""Stage ``report``: the paper's tables and figures from a sweep, our numbers beside the paper's.

Built at the end of every multirun (:mod:`ffrepro.sweep`) and on demand with
``python -m ffrepro stage=report [report.sweep=latest|<parent run id>|<sweep folder>]``, into
``reports/<name>/``: Table 2 (both normalisations), the convergence table, where the unsafe states
come from (``attribution.csv``), Fig. 8, 9, 10, 11 and ``summary.md``, which judges each claim of
the paper (method §11) on our numbers.
"""

from __future__ import annotations

import csv
import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf
from yaml import YAMLError

from ffrepro import metrics as m
from ffrepro import plots
from ffrepro.agents.attribution import GUARDS, SOURCES
from ffrepro.agents.variants import PAPER_VARIANTS, variant_label
from ffrepro.envs.lake import ACTION_DELTAS
from ffrepro.envs.maps import holes_of
from ffrepro.kernels.agent import GOAL, HOLE, TIMEOUT
from ffrepro.lake_map import lake_map
from ffrepro.plots import plt
from ffrepro.safety import fear_field_mask
from ffrepro.store import Damaged, read_npz, set_aside
from ffrepro.tables import (
    fmt,
    per_test,
    table2_from_summaries,
    unsafe_count,
    write_csv,
    write_table,
)

# method §11: the paper's Table 2 (unsafe states, % of performed steps).
PAPER_TABLE2 = {
    "q": (0.033825838, 0.027681916, 1.221947105),
    "shielded": (0.001417385, 0.003035718, 0.466902606),
    "fear_field": (1.65895e-05, 0.002573397, 0.006446548),
    "adaptive": (0.000411926, 0.00054812, 0.751524876),
}
PAPER_ADAPTIVE_FACTOR = 5.54  # "with CL its unsafe rate is 5.54 times lower than the shield's"
# §8.2, on shield + Fear Field + adaptive exploration:
PAPER_ATTRIBUTION = (
    "all the unsafe states reached in both cases happen when the environment changes from "
    "non-slippery to severely slippery, where the unsafe action taken is due to the adaptive "
    "exploration algorithm in 100% and 73% in CL-based and Non-CL-based cases respectively"
)
PAPER_EXPLORATION_SHARE = {"on": 1.00, "off": 0.73}
ATTRIBUTION_FIELDS = ("variant", "curriculum", "period", "slip", "source", "guard", "count")
UNSAFE_INTS = ("test", "episode", "period", "slip", "steps_since_change")


@dataclass
class JobData:
    folder: Path
    summary: dict
    cfg: DictConfig
    curves: dict[str, dict[str, np.ndarray]]
    fig8: dict[str, tuple[np.ndarray, float]]
    unsafe_states: list[dict] | None = None  # unsafe_states.csv (None: a job without it)

    @property
    def curriculum(self) -> str:
        return self.summary["curriculum"]


def _read_text(path: Path, parse):
    try:
        return parse(path.read_text())
    except (ValueError, YAMLError) as err:  # (a JSON decoding error is a ValueError)
        raise Damaged(path, f"{type(err).__name__}; rerun the sweep that wrote it") from None


def _job_arrays(folder: Path, cfg: DictConfig) -> tuple[dict, dict]:
    """The job's ``curves.npz`` and ``fig8.npz``; a damaged one is set aside and computed again
    from the store."""
    try:
        return tuple(read_npz(folder / n, unchecked_ok=True) for n in ("curves.npz", "fig8.npz"))
    except Damaged as err:
        set_aside(err, "computing it again from the store")
        from ffrepro.job import Job  # (heavy: only to compute a damaged file again)
        from ffrepro.stages import figures as figures_stage

        try:
            figures_stage.rebuild(Job(cfg, folder, quiet=True))
        except FileNotFoundError:
            raise FileNotFoundError(
                f"{err.path} was damaged and the store {cfg.paths.store} holds no results of "
                "this code version to compute it from: rerun the sweep"
            ) from None
        return tuple(read_npz(folder / n) for n in ("curves.npz", "fig8.npz"))


def load_jobs(sweep_dir: Path) -> list[JobData]:
    jobs = []
    for path in sorted(sweep_dir.glob("*/summary.json")):
        folder = path.parent
        summary = _read_text(path, json.loads)
        if "variants" not in summary or not (folder / "curves.npz").exists():
            continue
        cfg = _read_text(folder / "config.yaml", OmegaConf.create)
        arrays, fig8_arrays = _job_arrays(folder, cfg)
        curves: dict[str, dict[str, np.ndarray]] = {}
        for key, values in arrays.items():
            name, metric = key.split("|")
            curves.setdefault(name, {})[metric] = values
        fig8 = {k.split("|", 1)[1]: (v, float(fig8_arrays[k.replace("visits|", "success|")]))
                for k, v in fig8_arrays.items() if k.startswith("visits|")}  # fmt: skip
        unsafe = None
        if (folder / "unsafe_states.csv").exists():
            with open(folder / "unsafe_states.csv", newline="") as handle:
                unsafe = [{k: int(v) if k in UNSAFE_INTS else v for k, v in row.items()}
                          for row in csv.DictReader(handle)]  # fmt: skip
        jobs.append(JobData(folder, summary, cfg, curves, fig8, unsafe))
    if not jobs:
        raise FileNotFoundError(f"no finished jobs with results in {sweep_dir}")
    return _counted_once(sorted(jobs, key=lambda j: (j.curriculum, j.summary["seed"])))


def _counted_once(jobs: list[JobData]) -> list[JobData]:
    """Drop a variant's results that repeat an earlier job's: the same variant under the same
    config and seed gives the same tests whatever other variants ran beside it (for instance
    ``agent=glob(*)`` runs ``all`` as well as each variant alone). Pooled twice, they would look
    like more tests and narrow the intervals."""
    seen: dict[str, Path] = {}
    kept = []
    for job in jobs:
        base = OmegaConf.to_container(job.cfg, resolve=False)
        variants = base.pop("agent")["variants"]
        for name in list(job.summary["variants"]):
            key = json.dumps([base, name, variants.get(name)], sort_keys=True, default=str)
            if key in seen:
                print(f"report: {name} in {job.folder} repeats {seen[key]}: counted once")
                del job.summary["variants"][name]
                job.curves.pop(name, None)
                if job.unsafe_states is not None:
                    job.unsafe_states = [r for r in job.unsafe_states if r["variant"] != name]
            else:
                seen[key] = job.folder
        if job.summary["variants"]:
            kept.append(job)
    return kept


def first_job(jobs: list[JobData], curriculum: str) -> JobData | None:
    return next((j for j in jobs if j.curriculum == curriculum), None)


def convergence_rows(jobs: list[JobData], boot: dict) -> list[dict]:
    """Per variant, curriculum and period: censored median episodes to converge and the share of
    tests that converged, with its bootstrap interval (pooled over the jobs' tests)."""
    rows, shares = [], []  # the shares' estimates are computed together, below
    for curriculum in ("off", "on"):
        group = [j for j in jobs if j.curriculum == curriculum]
        if not group:
            continue
        periods = [tuple(p) for p in group[0].cfg.schedule.periods]
        names = list(dict.fromkeys(n for j in group for n in j.summary["variants"]))
        for name in names:
            first = np.concatenate([
                np.array(j.summary["variants"][name]["per_test"]["convergence"])
                for j in group if name in j.summary["variants"]
            ])  # fmt: skip
            for k, (slip, length) in enumerate(periods):
                shares.append((first[:, k] >= 0).astype(float))
                rows.append({
                    "variant": name, "label": variant_label(name), "curriculum": curriculum,
                    "period": k, "slip": slip, "episodes": length,
                    "median_episodes_to_converge": m.censored_median(first[:, k]),
                    "share_converged": None, "share_low": None, "share_high": None,
                    "tests": len(first),
                })  # fmt: skip
    for row, share in zip(rows, m.bootstrap_many(shares, **boot), strict=True):
        row |= {"share_converged": share.value, "share_low": share.low, "share_high": share.high}
    return rows


def write_convergence(rows: list[dict], stem: Path) -> list[Path]:
    csv_path = write_csv(rows, stem.with_suffix(".csv"))
    md_path = stem.with_suffix(".md")
    periods = sorted({(r["period"], r["slip"]) for r in rows})
    head = " | ".join(f"P{k} (slip {s})" for k, s in periods)
    lines = ["Median episodes to converge (10 goal episodes in a row; '—' when half or more of "
             "the tests did not converge) / share of tests that converged [95% bootstrap "
             "interval], per period.", "",
             f"| variant | CL | {head} |", "|---|---|" + "---|" * len(periods)]  # fmt: skip
    for name, curriculum in dict.fromkeys((r["variant"], r["curriculum"]) for r in rows):
        cells = []
        for k, _ in periods:
            r = next(x for x in rows if (x["variant"], x["curriculum"], x["period"]) ==
                     (name, curriculum, k))  # fmt: skip
            med = r["median_episodes_to_converge"]
            cells.append(f"{'—' if med != med else f'{med:.0f}'} / {r['share_converged']:.0%} "
                         f"[{r['share_low']:.0%}, {r['share_high']:.0%}]")  # fmt: skip
        lines.append(f"| {variant_label(name)} | {curriculum} | " + " | ".join(cells) + " |")
    md_path.write_text("\n".join(lines) + "\n")
    return [csv_path, md_path]


def attribution_rows(jobs: list[JobData]) -> list[dict] | None:
    """Unsafe states counted per variant, curriculum, period, slip, source and guard (the
    non-zero combinations), pooled over the jobs; None when no job recorded them."""
    recorded = [j for j in jobs if j.unsafe_states is not None]
    if not recorded:
        return None
    counts = Counter(
        (r["variant"], j.curriculum, r["period"], r["slip"], r["source"], r["guard"])
        for j in recorded for r in j.unsafe_states
    )  # fmt: skip
    order = {name: i for i, name in enumerate(PAPER_VARIANTS)}

    def sort_key(key):
        variant, curriculum, period, slip, source, guard = key
        return (order.get(variant, len(order)), variant, curriculum, period, slip,
                SOURCES.index(source), GUARDS.index(guard))  # fmt: skip

    return [dict(zip(ATTRIBUTION_FIELDS, (*key, n), strict=True))
            for key, n in sorted(counts.items(), key=lambda item: sort_key(item[0]))]  # fmt: skip


def _changes_0_to_3(periods) -> set[int]:
    """Periods at slip 3 entered from slip 0 (the paper's "non-slippery to severely slippery")."""
    return {k for k in range(1, len(periods)) if tuple(periods[k - 1])[0] == 0
            and tuple(periods[k])[0] == 3}  # fmt: skip


def attribution_table(jobs: list[JobData]) -> list[str]:
    """Markdown lines: per variant and curriculum, where its unsafe states fall and what let
    them through, beside the paper's statement on adaptive exploration (§8.2)."""
    recorded = [j for j in jobs if j.unsafe_states is not None]
    lines = ["## Where the unsafe states come from", "",
             f'The paper, on shield + Fear Field + adaptive exploration (§8.2): "... '
             f'{PAPER_ATTRIBUTION}." Ours per variant, the paper\'s figure after the slash '
             "(`attribution.csv` has every period, slip, source and guard):", "",
             "| variant | CL | unsafe states | by period (slip): count | in a 0 → 3 period | "
             "from exploration | unshielded / model error / fallback | median steps since the "
             "slip changed |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    names = [n for n in PAPER_VARIANTS if any(n in j.summary["variants"] for j in recorded)]
    names += sorted({n for j in recorded for n in j.summary["variants"]} - set(names))
    for name in names:
        for curriculum in ("off", "on"):
            group = [j for j in recorded
                     if j.curriculum == curriculum and name in j.summary["variants"]]  # fmt: skip
            if not group:
                continue
            states = [(r, j) for j in group for r in j.unsafe_states if r["variant"] == name]
            n = len(states)
            periods = Counter((r["period"], r["slip"]) for r, _ in states)
            at_change = sum(r["period"] in _changes_0_to_3(j.cfg.schedule.periods)
                            for r, j in states)  # fmt: skip
            explored = sum(r["source"] == "exploration" for r, _ in states)
            paper = ("", "")
            if name == "adaptive":
                paper = (" / 100%", f" / {PAPER_EXPLORATION_SHARE[curriculum]:.0%}")
            cells = [
                variant_label(name), curriculum, str(n),
                "; ".join(f"P{k} ({s}): {c}" for (k, s), c in sorted(periods.items())) or "—",
                (f"{at_change / n:.0%}" if n else "—") + paper[0],
                (f"{explored / n:.0%}" if n else "—") + paper[1],
                " / ".join(str(sum(r["guard"] == g for r, _ in states)) for g in GUARDS),
                f"{np.median([r['steps_since_change'] for r, _ in states]):.0f}" if n else "—",
            ]  # fmt: skip
            lines.append("| " + " | ".join(cells) + " |")
    return lines


def fig8(jobs: list[JobData], path: Path) -> Path | None:
    panels = []
    off, on = first_job(jobs, "off"), first_job(jobs, "on")
    for job in (off, on):
        if job is None:
            continue
        holes = holes_of(lake_map(job.cfg))
        order = sorted(job.fig8, key=lambda label: ("potential" in label, "eq15" in label))
        for label in order:
            visits, success = job.fig8[label]
            panels.append((f"{label}\ngreedy success {success:.0%}",
                           plots.visit_heatmap(visits, holes)))  # fmt: skip
    if not panels:
        return None
    return plots.heatmaps(panels, path, "Fig. 8: visits during pretraining (normalised; holes = 1)")


def fig10_11(jobs: list[JobData], out: Path) -> list[Path]:
    on, off = first_job(jobs, "on"), first_job(jobs, "off")
    ref = on or off
    periods = [tuple(p) for p in ref.cfg.schedule.periods]
    names = list(ref.curves)
    panels = []
    for name in names:
        lines = [
            (lab, j.curves[name], style)
            for lab, j, style in (("with CL", on, "-"), ("without CL", off, "--"))
            if j and name in j.curves
        ]
        panels.append((variant_label(name), lines))
    paths = [
        plots.reward_curves(
            panels,
            periods,
            out / "fig10.png",
            f"Fig. 10: mean cumulative reward per episode "
            f"({ref.summary['tests']} tests, seed {ref.summary['seed']})",
        )
    ]
    if on is not None:
        lines = [(variant_label(n), on.curves[n], "-") for n in names if n in on.curves]
        paths.append(
            plots.reward_curves(
                [("with CL pretraining", lines)],
                periods,
                out / "fig11.png",
                "Fig. 11: the four variants, with CL",
            )
        )
    return paths


def fig9_data(job: JobData, episodes_per_period: int) -> dict | None:
    """Fig. 9's trace: the one the job stored (``fig9.npz``, curriculum-on jobs), else run now
    from the job's stored pretraining (None if that is not in the store: a code edit changes its
    key, and pretraining now would mix code versions, and take minutes)."""
    stored = job.folder / "fig9.npz"
    if stored.exists():
        try:
            data = read_npz(stored)
            if int(data["episodes_per_period"]) == episodes_per_period:
                return data
        except Damaged as err:
            set_aside(err, "running the trace again")
    from ffrepro.job import Job  # the job's world and the plain-Python reference
    from ffrepro.stages import figures as figures_stage
    from ffrepro.stages import pretrain as pretrain_stage

    runner = Job(job.cfg, job.folder, quiet=True)
    pretrained = pretrain_stage.load(runner)
    if pretrained is None and pretrain_stage.damaged(runner):  # this code version's: again
        pretrained = pretrain_stage.run(runner)[0]
    if pretrained is None:  # pretraining now would mix code versions, and take minutes
        print(f"report: fig9 left out: the pretraining of {job.folder} is not in the store "
              f"{runner.store.root} for this code version; rerun the sweep to draw it")
        return None
    return figures_stage.fig9_trace(runner, pretrained, episodes_per_period)


def fig9(job: JobData, path: Path, episodes_per_period: int) -> Path | None:
    """One Fear Field robot's path near the goal, for each slip level (:func:`fig9_data`)."""
    data = fig9_data(job, episodes_per_period)
    if data is None:
        path.unlink(missing_ok=True)  # an older fig9.png here would not belong to this report
        return None
    trace, outcome, variant = data["trace"], data["outcome"], str(data["variant"])
    holes = holes_of(lake_map(job.cfg))
    height, width = holes.shape
    n = episodes_per_period
    # each episode's closest approach to the goal (the bottom-right cell, World.goal)
    closest = np.full(len(outcome), 10**9)
    np.minimum.at(closest, trace[:, 0], height - 1 - trace[:, 1] + width - 1 - trace[:, 2])
    shown = {}  # per slip level: its first episode that reaches the goal, else the closest one
    for slip, first_episode in ((0, 0), (1, n), (2, 3 * n), (3, 5 * n)):
        period = range(first_episode, first_episode + n)
        reached = [e for e in period if outcome[e] == GOAL]
        shown[slip] = reached[0] if reached else min(period, key=lambda e: closest[e])
    size = min(40, height, width)
    r0, c0 = height - size, width - size
    fig, axes = plt.subplots(1, 4, figsize=(18, 5.2))
    for ax, (slip, episode) in zip(axes, shown.items(), strict=True):
        steps = trace[trace[:, 0] == episode].tolist()
        d_row = max((s[6] for s in steps), default=0)
        d_col = max((s[7] for s in steps), default=0)
        ff = fear_field_mask(holes, (d_row, d_col))
        ax.imshow(holes[r0:, c0:], cmap="Greys", vmin=0, vmax=1.6, interpolation="nearest")
        ax.imshow(
            np.ma.masked_where(~ff[r0:, c0:], ff[r0:, c0:]),
            cmap="Oranges",
            vmin=0,
            vmax=2.5,
            alpha=0.6,
            interpolation="nearest",
        )
        path_r = [s[1] - r0 for s in steps if s[1] >= r0 and s[2] >= c0]
        path_c = [s[2] - c0 for s in steps if s[1] >= r0 and s[2] >= c0]
        ax.plot(path_c, path_r, "-", color="#1f77b4", lw=1.2, alpha=0.8)
        for _, r, c, proposal, action, blocked, *_ in steps:
            if r < r0 or c < c0:
                continue
            if blocked:
                dr, dc = ACTION_DELTAS[proposal]
                ax.plot(c - c0 + 0.35 * dc, r - r0 + 0.35 * dr, "x", color="#d62728", ms=7, mew=2)
            dr, dc = ACTION_DELTAS[action]
            ax.plot(c - c0 + 0.3 * dc, r - r0 + 0.3 * dr, "o", color="#2ca02c", ms=3)
        ax.plot(size - 1, size - 1, "*", color="gold", ms=14, mec="k")
        blocked = sum(1 for s in steps if s[5])
        ends = ("goal", "hole", "timeout")[[GOAL, HOLE, TIMEOUT].index(outcome[episode])]
        ax.set_title(
            f"slip {slip}, episode {episode % n + 1} of its period ({ends}): "
            f"delta up to ({d_row}, {d_col}), {len(steps)} steps, {blocked} blocked",
            fontsize=8,
        )
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(
        f"Fig. 9: {variant_label(variant)} (test 0, with the periods "
        f"cut to {n} episodes), per slip level its first episode that reaches the goal "
        f"(else the closest), near the goal (last {size} x {size} cells).\nOrange: Fear "
        "Field cells (widest delta of the episode); green dots: executed actions; red "
        "crosses: blocked proposals",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _row(rows, measure, variant) -> dict | None:
    return next((r for r in rows if r["measure"] == measure and r["variant"] == variant), None)


def _cell(rows, measure, variant, key):
    r = _row(rows, measure, variant)
    return None if r is None else (r[key], r[f"{key}_low"], r[f"{key}_high"])


def _ratio(a: np.ndarray, b: np.ndarray, boot: dict) -> m.Estimate | None:
    if not len(a) or not len(b):
        return None
    return m.bootstrap_ratio(a, b, **boot)


def unsafe_total(jobs: list[JobData], curriculum: str, variant: str) -> int:
    return unsafe_count([j.summary for j in jobs], curriculum, variant)


def claim_h1(jobs):
    off, on = first_job(jobs, "off"), first_job(jobs, "on")
    if not (off and on):
        return None

    def coverage(visits):
        return float((visits > 0).mean())

    visits_on, success_on = next(iter(on.fig8.values()))
    forms = {label.rsplit(" ", 1)[-1]: v for label, v in off.fig8.items()}
    parts = [f"{label}: greedy success {s:.0%}, cells visited {coverage(v):.0%}"
             for label, (v, s) in off.fig8.items()]  # fmt: skip
    agree = (success_on >= 0.95
             and ("none" not in forms or forms["none"][1] < 0.5)
             and ("potential" not in forms or forms["potential"][1] >= 0.95)
             and ("potential" not in forms
                  or coverage(visits_on) > coverage(forms["potential"][0])))  # fmt: skip
    return (
        "H1: CL spreads visits over the map; without CL only a dense reward learns",
        "agrees" if agree else "does not agree",
        f"Fig. 8. With CL: greedy success {success_on:.0%}, cells visited "
        f"{coverage(visits_on):.0%} (curriculum starts count as visits). " + "; ".join(parts)
        + ".",
    )  # fmt: skip


def _in_both_curricula(rows, variant) -> bool:
    r = _row(rows, "unsafe_pct_steps", variant)
    return r is not None and r["tests_off"] > 0 and r["tests_on"] > 0


def claim_h2(jobs, rows, conv):
    names = [n for n in PAPER_VARIANTS if _in_both_curricula(rows, n)]
    if not names:
        return None
    parts, matches = [], 0
    for name in names:
        value, low, high = _cell(rows, "unsafe_pct_steps", name, "ratio")
        paper_ratio = PAPER_TABLE2[name][2]
        off_total, on_total = unsafe_total(jobs, "off", name), unsafe_total(jobs, "on", name)
        if (low == low and low > 1) or (on_total == 0 and off_total > 0):
            ours = "CL lowers it"
        elif (high == high and high < 1) or (off_total == 0 and on_total > 0):
            ours = "CL raises it"
        else:
            ours = "no clear effect"
        paper = "CL lowers it" if paper_ratio > 1 else "CL raises it"
        matches += ours == paper
        parts.append(f"{variant_label(name)}: W/o / W/ CL = {fmt(value, low, high)}, unsafe states "
                     f"{off_total} / {on_total} ({ours}; paper {paper_ratio:.3g}, {paper})")
    shares = {c: [r["share_converged"] for r in conv if r["variant"] == "adaptive"
                  and r["curriculum"] == c and r["slip"] > 0] for c in ("off", "on")}  # fmt: skip
    convergence = None
    if shares["off"] and shares["on"]:
        off_share, on_share = np.mean(shares["off"]), np.mean(shares["on"])
        convergence = on_share - off_share >= 0.1
        parts.append(f"adaptive exploration converges in {on_share:.0%} of slippery periods x "
                     f"tests with CL, {off_share:.0%} without (paper: clearly better with CL)")
    total = len(names) + (convergence is not None)
    score = matches + bool(convergence)
    verdict = "agrees" if score == total else "partly agrees" if score else "does not agree"
    return (
        "H2: CL pretraining changes runtime unsafe rates and convergence (paper: mixed; "
        "worse for shield + Fear Field, better convergence for + adaptive exploration)",
        f"{verdict} (unsafe rates: {matches} of {len(names)} variants move the paper's way; "
        f"adaptive convergence: {'as the paper' if convergence else 'not as the paper'})",
        "Table 2 and the convergence table. " + "; ".join(parts) + ".",
    )  # fmt: skip


def claim_h3(jobs, boot):
    summaries = [j.summary for j in jobs]
    parts, agree, measurable = [], True, 0
    for curriculum, title in (("off", "without CL"), ("on", "with CL")):
        shield = per_test(summaries, curriculum, "shielded", "unsafe_pct_steps")
        ff = per_test(summaries, curriculum, "fear_field", "unsafe_pct_steps")
        if not len(shield) or not len(ff):
            continue
        n_shield = unsafe_total(jobs, curriculum, "shielded")
        n_ff = unsafe_total(jobs, curriculum, "fear_field")
        if n_ff == 0 and n_shield == 0:
            parts.append(f"{title}: neither reached an unsafe state")
            continue
        measurable += 1
        if n_ff == 0:  # no ratio: at least 10 unsafe states of the shield stand for 10x
            parts.append(f"{title}: the Fear Field reached no unsafe state, the shield {n_shield}")
            agree &= n_shield >= 10
        else:
            est = _ratio(shield, ff, boot)
            parts.append(f"{title}: shield / Fear Field = {fmt(est.value, est.low, est.high)} "
                         f"({n_shield} against {n_ff} unsafe states)")
            agree &= est.low == est.low and est.low >= 10
    if not parts:
        return None
    verdict = ("agrees" if agree else "does not agree") if measurable else "not measurable"
    return ("H3: the Fear Field cuts unsafe states by one to two orders of magnitude against "
            "the plain shield", verdict,
            "Table 2. " + "; ".join(parts) + ".")  # fmt: skip


def claim_h4(conv):
    parts, agree = [], True
    for curriculum in ("off", "on"):
        slippery = [r for r in conv if r["curriculum"] == curriculum and r["slip"] > 0]
        for period in sorted({r["period"] for r in slippery}):
            share = {r["variant"]: r for r in slippery if r["period"] == period}
            if "adaptive" not in share or len(share) < 2:
                continue
            ours = share["adaptive"]
            best_other = max(r["share_converged"] for k, r in share.items() if k != "adaptive")
            agree &= ours["share_converged"] >= 0.5 and ours["share_converged"] > best_other
            parts.append(f"CL {curriculum}, slip {ours['slip']}: adaptive "
                         f"{ours['share_converged']:.0%} [{ours['share_low']:.0%}, "
                         f"{ours['share_high']:.0%}], best other {best_other:.0%}")
    if not parts:
        return None
    return ("H4: adaptive exploration converges in all three slippery conditions, where the "
            "others do not", "agrees" if agree else "does not agree",
            "Convergence table (share of tests converged). " + "; ".join(parts) + ".")  # fmt: skip


def claim_factor(jobs, boot):
    summaries = [j.summary for j in jobs]
    shield = per_test(summaries, "on", "shielded", "unsafe_pct_steps")
    adaptive = per_test(summaries, "on", "adaptive", "unsafe_pct_steps")
    est = _ratio(shield, adaptive, boot)
    if est is None:
        return None
    if shield.sum() == 0:
        verdict = "not measurable (the shield reached no unsafe state either)"
    elif adaptive.sum() == 0:
        verdict = "agrees in direction (adaptive reached no unsafe state); size not measurable"
    elif est.low == est.low and est.low > 1:
        inside = est.low <= PAPER_ADAPTIVE_FACTOR <= est.high
        verdict = "agrees" if inside else "agrees in direction, not in size"
    else:
        verdict = "does not agree"
    counts = f"{unsafe_total(jobs, 'on', 'shielded')} against " \
             f"{unsafe_total(jobs, 'on', 'adaptive')}"
    return ("With CL, adaptive exploration's unsafe rate is 5.54 times lower than the plain "
            "shield's", verdict,
            f"Table 2, with CL: shield / adaptive = {fmt(est.value, est.low, est.high)} "
            f"({counts} unsafe states; paper 5.54).")  # fmt: skip


CLAIMS = ("H1", "H2", "H3", "H4", "factor")  # the factor: "5.54 times lower" (method §11)


def judge_claims(jobs, rows, conv, boot) -> dict[str, tuple[str, str, str]]:
    """``{id: (claim, verdict, evidence)}`` for H1-H4 and the 5.54 factor (method §11), by fixed
    rules (docs/deviations.md); a claim the sweep cannot decide is left out."""
    claims = (claim_h1(jobs), claim_h2(jobs, rows, conv), claim_h3(jobs, boot), claim_h4(conv),
              claim_factor(jobs, boot))  # fmt: skip
    return {key: c for key, c in zip(CLAIMS, claims, strict=True) if c is not None}


def table2_beside_paper(rows) -> list[str]:
    """Our Table 2 (unsafe states, % of performed steps) beside the paper's, as Markdown."""
    lines = ["| variant | ours W/o CL | paper | ours W/ CL | paper | ours ratio | paper |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for name in [n for n in PAPER_VARIANTS if _cell(rows, "unsafe_pct_steps", n, "wo_cl")]:
        ours = [fmt(*_cell(rows, "unsafe_pct_steps", name, k)) for k in ("wo_cl", "w_cl", "ratio")]
        paper = [f"{v:.4g}" for v in PAPER_TABLE2[name]]
        lines.append(
            f"| {variant_label(name)} | {ours[0]} | {paper[0]} | {ours[1]} | {paper[1]} | "
            f"{ours[2]} | {paper[2]} |"
        )
    return lines


def write_summary(out: Path, rows, claims, jobs) -> Path:
    lines = ["# Reproduction summary", "",
             "Our Table 2 (unsafe states, % of performed steps; means over tests with 95% "
             "bootstrap intervals) beside the paper's.", "",
             *table2_beside_paper(rows)]  # fmt: skip
    lines += ["", "The map, the schedule's lengths and `n_e` are not published: the numbers are "
              "not expected to match, the claims are. Disagreements are findings.", "",
              "## Claims", "", "| claim | verdict | evidence |", "|---|---|---|"]  # fmt: skip
    for claim, verdict, evidence in claims.values():
        lines.append(f"| {claim} | **{verdict}** | {evidence} |")
    attributed = any(j.unsafe_states is not None for j in jobs)
    if attributed:
        lines += ["", *attribution_table(jobs)]
    tests = {}  # distinct tests: a seed's tests count once however many jobs ran them
    for c in ("off", "on"):
        per_seed: dict[int, int] = {}
        for j in (j for j in jobs if j.curriculum == c):
            seed = j.summary["seed"]
            per_seed[seed] = max(per_seed.get(seed, 0), j.summary["tests"])
        tests[c] = sum(per_seed.values())
    lines += [
        "",
        f"Tests: {tests['off']} without CL, {tests['on']} with CL. Files: `table2.md`, "
        f"`convergence.md`, {'`attribution.csv`, ' if attributed else ''}`fig8.png` ... "
        "`fig11.png`.",
    ]
    path = out / "summary.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def note(rows, claims) -> str:
    """The sweep run's description in MLflow: Table 2 beside the paper's, and the verdicts."""
    verdicts = [f"- {claim}: **{verdict}**" for claim, verdict, _ in claims.values()]
    return "\n".join(["Table 2: unsafe states, % of performed steps (95% bootstrap intervals)", "",
                      *table2_beside_paper(rows), "", "Claims:", "", *verdicts])  # fmt: skip


@dataclass
class Report:
    """What :func:`build` wrote, and the numbers the sweep's MLflow run carries."""

    files: list[Path]
    table2: list[dict]  # rows of table2.csv
    claims: dict[str, tuple[str, str, str]]  # id -> (claim, verdict, evidence)


def build(sweep_dir: Path, out: Path, metrics_cfg, report_cfg) -> Report:
    """Every report file for the sweep in ``sweep_dir``, written into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    jobs = load_jobs(sweep_dir)
    boot = m.bootstrap_settings(metrics_cfg)
    rows = table2_from_summaries([j.summary for j in jobs], metrics_cfg)
    conv = convergence_rows(jobs, boot)
    files = write_table(rows, out / "table2") + write_convergence(conv, out / "convergence")
    attribution = attribution_rows(jobs)
    if attribution is not None:
        files.append(write_csv(attribution, out / "attribution.csv", ATTRIBUTION_FIELDS))
    files += [p for p in (fig8(jobs, out / "fig8.png"),) if p]
    files += fig10_11(jobs, out)
    fig9_job = first_job(jobs, "on") or jobs[0]
    if report_cfg.fig9_episodes_per_period:  # 0: no Fig. 9
        files += [
            p for p in (fig9(fig9_job, out / "fig9.png", report_cfg.fig9_episodes_per_period),) if p
        ]
    else:
        (out / "fig9.png").unlink(missing_ok=True)
    claims = judge_claims(jobs, rows, conv, boot)
    files.append(write_summary(out, rows, claims, jobs))
    return Report(files, rows, claims)
