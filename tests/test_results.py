"""A sweep's jobs read back for the report: each variant's results counted once."""

from ffrepro.report.jobs import counted_once


def test_a_variant_repeated_by_a_second_job_is_counted_once(sweep_job):
    jobs = [
        sweep_job("all", ["q", "shielded"]),
        sweep_job("q", ["q"]),  # agent=glob(*) runs q alone as well as in `all`
        sweep_job("q_seed1", ["q"], seed=1),  # another seed: other tests
        sweep_job("q_alpha", ["q"], alpha=0.2),  # another config: other numbers
    ]
    kept = counted_once(jobs)
    assert [j.folder.name for j in kept] == ["all", "q_seed1", "q_alpha"]
    assert list(kept[0].summary["variants"]) == ["q", "shielded"]


def test_a_repeated_variant_drops_its_unsafe_states_too(attributed_job):
    first = attributed_job("all", "on", [("q", 1, "greedy", "unshielded")])
    again = attributed_job("q", "on", [("q", 1, "greedy", "unshielded")], also=("fear_field",))
    kept = counted_once([first, again])
    assert [list(j.summary["variants"]) for j in kept] == [["q", "shielded"], ["fear_field"]]
    assert [r["variant"] for j in kept for r in j.unsafe_states] == ["q"]
