"""The repository stands alone: no path out of it, and every cited method section exists."""

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
METHOD = ROOT / "docs" / "method.md"
# "method §2, §5", "method §3-5", "docs/method.md §10-11": a prefix, then sections and ranges
CITATION = re.compile(r"method(?:\.md)? ((?:§\d+(?:-\d+)?(?:, )?)+)")


def tracked_files() -> list[Path]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True, text=True
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [ROOT / name for name in out.split("\0") if name]


def cited_sections(text: str) -> set[int]:
    sections = set()
    for match in CITATION.finditer(text):
        for first, last in re.findall(r"§(\d+)(?:-(\d+))?", match.group(1)):
            sections.update(range(int(first), int(last or first) + 1))
    return sections


def test_no_file_points_outside_the_repository():
    outside = "../" + "shared"  # spelled in two parts so that this file does not match itself
    offenders = [
        str(path.relative_to(ROOT))
        for path in tracked_files()
        if path.is_file() and outside in path.read_text(errors="ignore")
    ]
    assert offenders == []


def test_nothing_cites_the_outside_spec():
    old = "SPEC" + " §"  # (spelled in two parts so that this file does not match itself)
    assert [str(p.relative_to(ROOT)) for p in tracked_files()
            if p.is_file() and old in p.read_text(errors="ignore")] == []  # fmt: skip


def test_method_has_the_eleven_numbered_sections_in_order():
    numbers = [int(n) for n in re.findall(r"^## (\d+)\. ", METHOD.read_text(), re.MULTILINE)]
    assert numbers == list(range(1, 12))


def test_citation_pattern_on_hand_written_examples():
    assert cited_sections("(paper §7; method §2, §5, §6)") == {2, 5, 6}
    assert cited_sections("see method §3-5 and docs/method.md §10-11") == {3, 4, 5, 10, 11}
    assert cited_sections("paper §8.1 only") == set()


def test_every_cited_method_section_exists():
    headings = set(map(int, re.findall(r"^## (\d+)\. ", METHOD.read_text(), re.MULTILINE)))
    cited: dict[int, list[str]] = {}
    for path in tracked_files():
        if path.suffix in {".py", ".md", ".yaml", ".sh"} and path.is_file():
            for section in cited_sections(path.read_text(errors="ignore")):
                cited.setdefault(section, []).append(str(path.relative_to(ROOT)))
    missing = {s: files for s, files in cited.items() if s not in headings}
    assert cited and missing == {}


def test_docs_mlflow_lists_every_name_the_tracking_records_make():
    """docs/mlflow.md's table of names is the code's (:func:`ffrepro.tracking.records.names`):
    a name added, renamed or dropped in the code without its line here fails."""
    from ffrepro.tracking import records

    text = (ROOT / "docs" / "mlflow.md").read_text()
    listed = set(re.findall(r"^\| `([^`]+)` \| ([a-z ]+) \|", text, flags=re.MULTILINE))
    made = {(name, kind) for kind, names in records.names().items() for name in names}
    assert listed == made, (sorted(listed - made), sorted(made - listed))
