"""The repository stands alone: no path out of it, and every cited method section exists. The
front page and the manuals: every relative link resolves, and every command in the README works (a
typo in an override, a script, a module's arguments or a marker fails here)."""

import argparse
import functools
import importlib
import importlib.util
import re
import shlex
import subprocess
import tomllib
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra._internal.utils import get_args_parser
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException, OverrideParseException
from omegaconf import open_dict
from omegaconf.errors import OmegaConfBaseException

from ffrepro.config import ConfigError, validate

ROOT = Path(__file__).resolve().parents[1]
METHOD = ROOT / "docs" / "method.md"
# "method §2, §5", "method §3-5", "docs/method.md §10-11": a prefix, then sections and ranges
CITATION = re.compile(r"method(?:\.md)? ((?:§\d+(?:-\d+)?(?:, )?)+)")


@functools.cache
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


# --- The front page and the manuals: every link resolves, every command in the README works ---

PAGES = [ROOT / "README.md", ROOT / "CHANGELOG.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.MULTILINE | re.DOTALL)
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
SPAN = re.compile(r"`([^`\n]+)`")
SHELL = {"bash", "sh", "shell", "console"}
# a command's start, in a code span of the prose (a span like `python -m ffrepro.store` is one)
COMMAND_START = ("python -m ", "bash ", "pytest")
PLACEHOLDER = re.compile(r"<[a-z][^<>\n]*>")  # <folder>, <parent run id>: the reader's own value


def prose(text: str) -> str:
    """``text`` without its fenced code blocks."""
    return FENCE.sub("", text)


def anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces as hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    headings = re.findall(r"^#+ (.+)$", prose(path.read_text()), re.MULTILINE)
    return {anchor(h) for h in headings}


def is_tracked(goal: Path) -> bool:
    """A link must reach a file a clone has: one git tracks, or a folder holding one. A file that
    exists here but is ignored (a generated report never committed) is a broken link on a clone."""
    return any(file == goal or goal in file.parents for file in tracked_files())


def broken_links(path: Path, present=is_tracked) -> list[str]:
    broken = []
    for target in LINK.findall(prose(path.read_text())):
        if re.match(r"[a-z]+:", target):  # https:, mailto:: not a file of the repository
            continue
        file, _, fragment = target.partition("#")
        goal = (path.parent / file).resolve() if file else path
        if (file and not present(goal)) or (fragment and fragment not in anchors(goal)):
            broken.append(target)
    return broken


def commands(text: str) -> list[list[str]]:
    """The shell commands of a page, each as its words: every line of its ``bash`` blocks
    (``\\``-continued lines joined, ``&&``/``;``/``|`` splitting one line into several) and every
    code span of its prose that starts as a command does. A ``<placeholder>`` becomes ``X``."""
    lines = [m.group(2).replace("\\\n", " ").splitlines()
             for m in FENCE.finditer(text) if m.group(1) in SHELL]  # fmt: skip
    lines = [line for block in lines for line in block]
    lines += [span for span in SPAN.findall(prose(text)) if span.startswith(COMMAND_START)]
    found = []
    for line in lines:
        lexer = shlex.shlex(PLACEHOLDER.sub("X", line), posix=True, punctuation_chars=";&|")
        lexer.whitespace_split, lexer.commenters = True, "#"
        words: list[str] = []
        for word in [*lexer, ";"]:
            if word.strip(";&|"):
                words.append(word)
            elif words:
                while words and re.fullmatch(r"[A-Z_]+=\S*", words[0]):  # VAR=value cmd
                    words.pop(0)
                found += [words] if words else []
                words = []
    return found


def test_commands_parse_hand_written_markdown():
    page = (
        "Run `python -m ffrepro.store du`, or `constraints.txt` (no command).\n\n"
        "```bash\n"
        "FOO=1 bash pipelines/smoke.sh seed=2   # a comment\n"
        "python -m venv .v && . .v/bin/activate\n"
        "python -m ffrepro stage=report report.sweep=<parent run id> \\\n"
        "  tests=3\n"
        "```\n\n"
        "```text\n$ python -m ffrepro env.map=bad.txt\n```\n"
    )
    assert commands(page) == [
        ["bash", "pipelines/smoke.sh", "seed=2"],
        ["python", "-m", "venv", ".v"],
        [".", ".v/bin/activate"],
        ["python", "-m", "ffrepro", "stage=report", "report.sweep=X", "tests=3"],
        ["python", "-m", "ffrepro.store", "du"],
    ]


def test_anchors_and_links_on_hand_written_pages(tmp_path):
    assert anchor("The shield and Fear Field, one state at a time") == (
        "the-shield-and-fear-field-one-state-at-a-time"
    )
    assert anchor("The report: `reports/calibration/`") == "the-report-reportscalibration"
    (tmp_path / "a.md").write_text(
        "# A page\n\n## Its part\n\n[ok](a.md#its-part) [self](#a-page) [web](https://x.org/y)\n"
        "[gone](b.md) [no such part](a.md#nope) ![figure](fig.png)\n\n```md\n[in code](c.md)\n```\n"
    )
    assert broken_links(tmp_path / "a.md", present=Path.exists) == ["b.md", "a.md#nope", "fig.png"]
    # on this checkout a.md exists, but a clone would not have it: every link of its own is broken
    assert broken_links(tmp_path / "a.md") == ["a.md#its-part", "b.md", "a.md#nope", "fig.png"]
    assert is_tracked(ROOT / "README.md") and is_tracked(ROOT / "docs")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    assert broken_links(page) == []


def pytest_problems(args: list[str]) -> list[str]:
    """What is wrong with a ``pytest`` command line: a path that does not exist, a marker that
    pyproject.toml does not declare."""
    with open(ROOT / "pyproject.toml", "rb") as file:
        markers = tomllib.load(file)["tool"]["pytest"]["ini_options"]["markers"]
    declared = {marker.split(":")[0].strip() for marker in markers}
    problems, words = [], iter(args)
    for word in words:
        if word == "-m":
            names = set(re.findall(r"\w+", next(words, ""))) - {"and", "or", "not"}
            problems += [f"marker {name!r} is not declared" for name in names - declared]
        elif word in ("-k", "-p", "-c", "-o", "--durations", "--deselect", "--ignore"):
            next(words, None)
        elif not word.startswith("-") and not (ROOT / word.split("::")[0]).exists():
            problems.append(f"no path {word}")
    return problems


def pip_problems(args: list[str]) -> list[str]:
    """What is wrong with a ``pip install`` line: a missing constraints or requirements file, a
    pinned version that is not constraints.txt's, an extra that pyproject.toml does not declare."""
    pins = dict(re.findall(r"^([\w.-]+)==(\S+)$", (ROOT / "constraints.txt").read_text(), re.M))
    with open(ROOT / "pyproject.toml", "rb") as file:
        extras = set(tomllib.load(file)["project"]["optional-dependencies"])
    problems, words = [], iter(args)
    for word in words:
        if word in ("-c", "-r") and not (ROOT / next(words, "")).exists():
            problems.append(f"no file after {word}")
        elif word in ("--index-url", "--extra-index-url"):
            next(words, None)
        elif "==" in word and pins.get(word.split("==")[0]) not in (None, word.split("==")[1]):
            problems.append(f"{word}: constraints.txt pins {pins[word.split('==')[0]]}")
        elif match := re.fullmatch(r"(\.[^\[]*)(?:\[(.*)\])?", word):
            path, wanted = match.groups()
            if not (ROOT / path).exists() or not set((wanted or "").split(",")) - {""} <= extras:
                problems.append(f"{word}: no such project or extra")
    return problems


class _Parsed(Exception):
    """The module's argparse accepted the arguments (raised instead of running the command)."""


def cli_problems(module: str, args: list[str], monkeypatch) -> list[str]:
    """Whether ``python -m <module> <args>`` is accepted by the module's ``main(argv)``: its
    argparse parses ``args`` (then the command is stopped before it runs)."""
    try:
        main = importlib.import_module(module).main
    except (ImportError, AttributeError) as err:
        return [f"{module}: {err}"]
    parse = argparse.ArgumentParser.parse_args

    def parse_then_stop(parser, *a, **kw):
        parse(parser, *a, **kw)
        raise _Parsed

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_then_stop)
    try:
        main(args)
    except _Parsed:
        return []
    except SystemExit as stop:  # argparse's error (2), or --help (0)
        return [] if stop.code == 0 else [f"{module}: its arguments {args} are refused"]
    finally:
        monkeypatch.undo()
    return [f"{module}: it ran without parsing its arguments"]


def ffrepro_problems(args: list[str], store: Path) -> list[str]:
    """What is wrong with ``python -m ffrepro <args>``: Hydra's own command line refuses it, or
    a job's config does not compose (an unknown key, group option or value) or does not validate
    as the CLI's does. A sweep's jobs: the first value of every swept override, then each other
    value in turn."""
    try:
        cli = get_args_parser().parse_args(args)
    except SystemExit:
        return [f"Hydra's command line refuses {args}"]
    placeholder = any("=X" in override for override in cli.overrides)
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        loader = GlobalHydra.instance().hydra.config_loader
        try:
            parsed = OverridesParser.create(config_loader=loader).parse_overrides(cli.overrides)
        except OverrideParseException as err:
            return [str(err)]
        choices = [list(o.sweep_string_iterator()) if o.is_sweep_override() else [None]
                   for o in parsed]  # fmt: skip
        if not cli.multirun and any(len(values) > 1 for values in choices):
            return [f"a sweep without -m: {args}"]
        jobs = [[v[0] for v in choices]]
        jobs += [jobs[0][:i] + [value] + jobs[0][i + 1 :]
                 for i, values in enumerate(choices) for value in values[1:]]  # fmt: skip
        overrides = [
            tuple(o.input_line if value is None else f"{o.get_key_element()}={value}"
                  for o, value in zip(parsed, job, strict=True))
            for job in jobs
        ]  # fmt: skip
        return [problem for job in overrides if (problem := job_problem(job, store, placeholder))]


@functools.cache
def job_problem(overrides: tuple[str, ...], store: Path, placeholder: bool) -> str | None:
    """Why a job's config does not compose or validate, or None (once per job: the README's
    commands share jobs); in an ``initialize_config_dir`` context."""
    try:
        cfg = compose("config", [*overrides, f"paths.store={store}"], return_hydra_config=True)
        with open_dict(cfg):
            del cfg["hydra"]
        if not placeholder:  # (a placeholder's value is the reader's: compose only)
            validate(cfg)
    except (HydraException, ConfigError, OmegaConfBaseException) as err:
        return f"{' '.join(overrides)}: {type(err).__name__}: {err}"
    return None


def command_problems(words: list[str], store: Path, monkeypatch) -> list[str]:
    """What is wrong with one command of the README (nothing, for a program not ours: mlflow,
    git, the shell's own)."""
    program, args = words[0], words[1:]
    if program == "pytest":
        return pytest_problems(args)
    if program == "bash":
        script = ROOT / args[0]
        if not script.is_file():
            return [f"no script {args[0]}"]
        syntax = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True)
        return [syntax.stderr] if syntax.returncode else []
    if not (re.fullmatch(r"python3?", program) and args[:1] == ["-m"] and len(args) > 1):
        return []
    module, args = args[1], args[2:]
    if module == "ffrepro":
        return ffrepro_problems(args, store)
    if module.startswith("ffrepro."):
        return cli_problems(module, args, monkeypatch)
    if module == "pytest":
        return pytest_problems(args)
    if module == "pip":
        return pip_problems(args)
    return [] if importlib.util.find_spec(module) else [f"no module {module}"]


README_COMMANDS = list(dict.fromkeys(map(tuple, commands((ROOT / "README.md").read_text()))))


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """The result store of the README's jobs (a generated map is made and cached there)."""
    return tmp_path_factory.mktemp("store")


def test_the_readme_shows_each_kind_of_command():
    """(So that a change of the page's form, which the parser would no longer see, fails here.)"""
    kinds = {tuple(words[:3]) if words[0] == "python" else tuple(words[:1])
             for words in README_COMMANDS}  # fmt: skip
    assert {("python", "-m", "ffrepro"), ("bash",), ("pytest",)} <= kinds


@pytest.mark.parametrize("words", README_COMMANDS, ids=" ".join)
def test_every_readme_command_works(words, store, monkeypatch):
    assert command_problems(list(words), store, monkeypatch) == []


def test_docs_mlflow_lists_every_name_the_tracking_records_make():
    """docs/mlflow.md's table of names is the code's (:func:`ffrepro.tracking.records.names`):
    a name added, renamed or dropped in the code without its line here fails."""
    from ffrepro.tracking import records

    text = (ROOT / "docs" / "mlflow.md").read_text()
    listed = set(re.findall(r"^\| `([^`]+)` \| ([a-z ]+) \|", text, flags=re.MULTILINE))
    made = {(name, kind) for kind, names in records.names().items() for name in names}
    assert listed == made, (sorted(listed - made), sorted(made - listed))
