"""A variant of one's own beside the paper's four (issue 23): the smoke sweep with
``shielded_adaptive`` (the shield with adaptive exploration, no Fear Field) gives the verdicts of
the smoke sweep without it, and shows it in Table 2, the convergence table, the attribution table
and Fig. 10-11."""

import csv

import pytest

from ffrepro.agents.variants import variant_label
from ffrepro.report import build, plots
from test_pipeline import ffrepro  # the CLI in a subprocess

FOUR = ["q", "shielded", "fear_field", "adaptive"]


def section(summary: str, title: str) -> list[str]:
    """The lines of ``summary.md`` from the heading ``title`` to the next blank line after its
    table."""
    lines = summary.splitlines()
    start = lines.index(title)
    end = next(i for i in range(start + 3, len(lines)) if not lines[i].startswith("|"))
    return lines[start:end]


@pytest.mark.slow
def test_a_fifth_variant_shows_everywhere_and_changes_no_verdict(
    tmp_path, make_cfg, monkeypatch, smoke_sweep
):
    ffrepro("-m", "experiment=smoke", "agent=[all,shielded_adaptive]", "report.name=five",
            cwd=tmp_path)  # fmt: skip
    four, five = smoke_sweep.report, tmp_path / "reports" / "five"
    summaries = {name: (out / "summary.md").read_text() for name, out in
                 (("four", four), ("five", five))}  # fmt: skip
    assert section(summaries["four"], "## Claims") == section(summaries["five"], "## Claims")
    with open(four / "table2.csv") as a, open(five / "table2.csv") as b:
        rows4, rows5 = list(csv.DictReader(a)), list(csv.DictReader(b))
    assert [r["variant"] for r in rows5] == [*FOUR, "shielded_adaptive"] * 2  # both measures
    assert [r for r in rows5 if r["variant"] != "shielded_adaptive"] == rows4  # the same tests
    beside = [line for line in summaries["five"].splitlines()
              if line.startswith("| shielded_adaptive |")]  # fmt: skip
    assert len(beside) == 3  # Table 2 beside the paper (its cells '—'), attribution off and on
    assert beside[0].endswith(" | — |")
    with open(five / "convergence.csv") as handle:
        converged = {(r["variant"], r["curriculum"]) for r in csv.DictReader(handle)}
    assert {("shielded_adaptive", "off"), ("shielded_adaptive", "on")} <= converged
    # the figures, drawn again from the sweep's jobs: what each panel and legend names
    drawn = {}
    save = plots.save

    def spy(fig, path, **kwargs):
        drawn[path.name] = [(ax.get_title(), [t.get_text() for t in ax.get_legend().get_texts()])
                            for ax in fig.axes if ax.get_legend()]  # fmt: skip
        return save(fig, path, **kwargs)

    monkeypatch.setattr(plots, "save", spy)
    (sweep_dir,) = {p.parent.parent for p in tmp_path.glob("multirun/*/*/*/config.yaml")
                    if "shielded_adaptive" in p.read_text()}  # fmt: skip
    cfg = make_cfg("experiment=smoke", "paths.store=/nonexistent")
    build.build(sweep_dir, tmp_path / "rebuilt", cfg.metrics, cfg.report)
    labels = [variant_label(n) for n in (*FOUR, "shielded_adaptive")]
    assert [title for title, _ in drawn["fig10.png"]] == labels  # one panel per variant
    assert drawn["fig11.png"] == [("with CL pretraining", labels)]
