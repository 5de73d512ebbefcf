"""The result store's compact entries and its housekeeping (issue 22): entries keep each array's
values bit for bit in the narrowest type; ``python -m ffrepro.store du | verify | gc``."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import ffrepro.store as store_module
from ffrepro.store import (
    DTYPES,
    PRETRAIN,
    Q_TABLES,
    Store,
    main,
    narrowest,
    read_npz,
    write_npz,
)


@pytest.mark.parametrize("values, dtype, narrow", [
    ([0, 255], np.int64, np.uint8),
    ([-1, 300], np.int64, np.int16),
    ([0, 70_000], np.int64, np.uint32),
    ([-1, 2**40], np.int64, np.int64),
    ([0, 2**63], np.uint64, np.uint64),
    ([0.5, -0.25, 3.0], np.float64, np.float32),
    ([0.1], np.float64, np.float64),  # 0.1 is not a float32
    ([1e-300], np.float64, np.float64),  # below float32's range
    ([1.5], np.float32, np.float32),
    ([True, False], np.bool_, np.bool_),
])  # fmt: skip
def test_narrowest_by_hand(values, dtype, narrow):
    assert narrowest(np.array(values, dtype)).dtype == narrow


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=60, deadline=None)
@given(hnp.arrays(st.sampled_from([np.int64, np.int8, np.uint64, np.float64, np.float32]),
                  hnp.array_shapes(min_dims=0, max_dims=3, max_side=5)))  # fmt: skip
def test_an_entry_reads_back_bit_for_bit(tmp_path_factory, value):
    store = Store(tmp_path_factory.mktemp("store"))
    store.save("runtime", "k", {"a": value, "f": value.astype(np.float64)}, {})
    back = store.load("runtime", "k")
    for name, original in (("a", value), ("f", value.astype(np.float64))):
        assert back[name].dtype == original.dtype and back[name].shape == original.shape
        assert back[name].tobytes() == original.tobytes()


def test_an_entry_is_narrow_and_compressed(tmp_path):
    steps = np.tile(np.arange(300, dtype=np.int64), 1000)  # 2.4 MB as int64
    path = Store(tmp_path).save("runtime", "k", {"steps": steps}, {"what": "test"})
    assert read_npz(path)["steps"].dtype == np.uint16  # on disk
    assert path.stat().st_size < steps.nbytes / 20
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["what"] == "test" and meta["format"] == 2 and "code" in meta


def test_an_entry_of_the_format_before_reads_as_it_is(tmp_path):
    store = Store(tmp_path)
    (tmp_path / "runtime").mkdir()
    old = {"q": np.arange(6, dtype=np.float32), "steps": np.arange(3, dtype=np.int64)}
    write_npz(store.path("runtime", "k"), old)  # checksummed, full types, no DTYPES
    back = store.load("runtime", "k")
    assert set(back) == set(old) and DTYPES not in back
    assert all(back[k].dtype == old[k].dtype and np.array_equal(back[k], old[k]) for k in old)


def entry(store, kind, key, code, nbytes, monkeypatch):
    monkeypatch.setattr(store_module, "source_hash", lambda: code)
    noise = np.random.default_rng(len(key)).random(nbytes // 8)  # incompressible
    return store.save(kind, key, {"x": noise}, {})


@pytest.fixture
def two_versions(tmp_path, monkeypatch):
    """A store with entries of the code versions 'old' and 'new' (new: the current), one of
    them corrupt."""
    store = Store(tmp_path / "store")
    old = [entry(store, "pretrain", "a", "old", 80_000, monkeypatch),
           entry(store, "runtime", "bb", "old", 40_000, monkeypatch)]  # fmt: skip
    new = [entry(store, "pretrain", "ccc", "new", 16_000, monkeypatch),
           entry(store, "runtime", "dddd", "new", 24_000, monkeypatch)]  # fmt: skip
    data = bytearray(new[1].read_bytes())
    data[len(data) // 2] ^= 0xFF  # a flipped bit in the middle of the array's bytes
    new[1].write_bytes(bytes(data))
    return store, old, new


def sizes(paths):
    return sum(p.stat().st_size + p.with_suffix(".json").stat().st_size for p in paths)


def test_du_by_kind_and_code_version(two_versions, capsys):
    store, old, new = two_versions
    assert main(["--store", str(store.root), "du"]) == 0
    out = capsys.readouterr().out
    assert f"4 entries, {sizes(old + new) / 1e6:,.1f} MB" in out
    lines = {tuple(line.split()[:2]): line for line in out.splitlines()[1:]}
    assert f"{sizes([old[0], new[0]]) / 1e6:,.1f} MB" in lines["kind", "pretrain"]
    assert f"{sizes(old) / 1e6:,.1f} MB" in lines["code", "old"]
    assert "(this code version)" in lines["code", "new"]
    assert "(this code version)" not in lines["code", "old"]


def test_verify_names_the_corrupt_entry(two_versions, capsys):
    store, old, new = two_versions
    assert main(["--store", str(store.root), "verify"]) == 1
    out = capsys.readouterr().out
    damaged = [line for line in out.splitlines() if line.startswith("damaged")]
    assert len(damaged) == 1 and damaged[0].startswith(f"damaged: {new[1]}: ")  # (: why)
    assert "4 entries, 1 damaged" in out


def test_gc_says_what_it_frees_then_frees_it(two_versions, capsys):
    store, old, new = two_versions
    freed = sizes(old)
    assert main(["--store", str(store.root), "gc", "--dry-run"]) == 0
    assert f"would free {freed / 1e6:,.1f} MB" in capsys.readouterr().out
    assert all(p.exists() for p in old + new)  # a dry run removes nothing
    assert main(["--store", str(store.root), "gc"]) == 0
    assert f"frees {freed / 1e6:,.1f} MB" in capsys.readouterr().out
    assert not any(p.exists() or p.with_suffix(".json").exists() for p in old)
    assert all(p.exists() for p in new)


def test_gc_older_than_a_date(two_versions, capsys):
    store, old, new = two_versions
    day = 86_400
    os.utime(new[0], (1_000 * day, 1_000 * day))  # 1972-09-27
    freed = sizes([new[0]])
    assert main(["--store", str(store.root), "gc", "--older-than", "1973-01-01"]) == 0
    assert f"frees {freed / 1e6:,.1f} MB" in capsys.readouterr().out
    assert not new[0].exists() and all(p.exists() for p in old + new[1:])


def test_bad_input_one_line(tmp_path):
    def run(*args):
        return subprocess.run([sys.executable, "-m", "ffrepro.store", *args],
                              capture_output=True, text=True)  # fmt: skip

    missing = run("--store", str(tmp_path / "none"), "du")
    assert missing.returncode == 2
    assert missing.stderr.strip().splitlines() == [
        f"python -m ffrepro.store: no store at {tmp_path / 'none'} (--store or FFREPRO_STORE)"]
    date = run("--store", str(tmp_path), "gc", "--older-than", "soon")
    assert date.returncode == 2 and "not a date (YYYY-MM-DD[THH:MM]): 'soon'" in date.stderr
    assert "du" in run("--help").stdout and "verify" in run("--help").stdout


@pytest.fixture
def q_tables(tmp_path):
    """A store with a pretraining and its Q-tables apart ('new'), and one written before, its
    Q-tables inside ('old'): 400 kB of incompressible float64 each, 80 kB of the rest each."""
    store = Store(tmp_path / "store")
    rng = np.random.default_rng(0)
    rest = {"visits": rng.random(10_000)}
    store.save(PRETRAIN, "new", rest, {})
    store.save(Q_TABLES, "new", {"q": rng.random(50_000)}, {})
    store.save(PRETRAIN, "old", rest | {"q": rng.random(50_000)}, {})
    return store, rest


def test_du_counts_the_q_tables_as_their_own_kind_also_inside_old_entries(q_tables, capsys):
    store, _ = q_tables
    main(["--store", str(store.root), "du"])
    lines = {tuple(line.split()[:2]): line for line in capsys.readouterr().out.splitlines()}
    assert lines["kind", Q_TABLES].split()[2] == "0.8"  # 2 x 400 kB
    assert lines["kind", PRETRAIN].split()[2] == "0.2"  # 2 x 80 kB


def test_gc_q_tables_says_what_it_frees_then_frees_it(q_tables, capsys):
    store, rest = q_tables
    before = {p: p.read_bytes() for p in store.root.rglob("*.npz")}
    assert main(["--store", str(store.root), "gc", "--q-tables", "--dry-run"]) == 0
    assert "the Q-tables of 2 pretrainings; would free 0.8 MB" in capsys.readouterr().out
    assert {p: p.read_bytes() for p in store.root.rglob("*.npz")} == before  # nothing removed
    assert main(["--store", str(store.root), "gc", "--q-tables"]) == 0
    assert "frees 0.8 MB" in capsys.readouterr().out
    assert not list(store.root.glob(f"{Q_TABLES}/*"))
    for key in ("new", "old"):  # the rest as it was; the old entry without its q, checksummed
        back = store.load(PRETRAIN, key)
        assert set(back) == {"visits"} and np.array_equal(back["visits"], rest["visits"])
    main(["--store", str(store.root), "gc", "--q-tables"])
    assert "the Q-tables of 0 pretrainings; frees 0.0 MB" in capsys.readouterr().out
