"""Provenance (:mod:`ffrepro.tracking.provenance`): the commit of the code, ``-dirty`` with
uncommitted changes, and the versions of the packages a run used."""

import subprocess

import pytest

from ffrepro.tracking import provenance


def git(repo, *args):
    return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True,
                          check=True).stdout.strip()  # fmt: skip


@pytest.fixture
def repo(tmp_path, monkeypatch):
    """A repository with one commit, holding the module's stand-in (``git_commit`` asks the git
    of the folder the module lies in)."""
    git(tmp_path, "init", "-q")
    git(tmp_path, "config", "user.email", "t@example.org")
    git(tmp_path, "config", "user.name", "t")
    (tmp_path / "code.py").write_text("x = 1\n")
    git(tmp_path, "add", "code.py")
    git(tmp_path, "commit", "-qm", "one")
    monkeypatch.setattr(provenance, "__file__", str(tmp_path / "code.py"))
    return tmp_path


def test_the_commit_is_heads_and_dirty_only_with_changes_to_tracked_files(repo):
    head = git(repo, "rev-parse", "HEAD")
    assert provenance.git_commit() == head and len(head) == 40
    (repo / "untracked.txt").write_text("not part of the code\n")
    assert provenance.git_commit() == head
    (repo / "code.py").write_text("x = 2\n")
    assert provenance.git_commit() == head + "-dirty"


def test_outside_a_repository_the_commit_is_unknown(tmp_path, monkeypatch):
    monkeypatch.setattr(provenance, "__file__", str(tmp_path / "code.py"))
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))
    assert provenance.git_commit() == "unknown"


def test_versions_name_python_and_every_package(monkeypatch):
    monkeypatch.setattr(provenance, "PACKAGES", ("numpy", "no-such-package-here"))
    found = provenance.versions()
    assert set(found) == {"python", "platform", "numpy", "no-such-package-here"}
    assert found["no-such-package-here"] == "not installed"
    import numpy

    assert found["numpy"] == numpy.__version__
