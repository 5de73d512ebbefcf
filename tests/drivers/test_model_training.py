"""Training the batched per-lane dynamics models (paper §3.4, §5, Table 3): what they learn,
batch independence, the full loop against torch, state and input errors."""

from __future__ import annotations

import numba
import numpy as np
import pytest
import torch

from ffrepro.agents.dynamics_model import ADAM_EPS, BETA1, BETA2, DynamicsModels
from ffrepro.drivers.model_training import fit


def slip_data(n_lanes: int, n: int, slip, seed: int = 0):
    """u in {-1, 0, 1} per dim, displacement d = (1 + slip) u (slip per lane or scalar)."""
    rng = np.random.default_rng(seed)
    u = rng.integers(-1, 2, size=(n_lanes, n, 2))
    factor = 1 + np.broadcast_to(np.asarray(slip), (n_lanes,))[:, None, None]
    return u, u * factor


def table_for(slip: int) -> np.ndarray:
    return np.array([-(1 + slip), 0, 1 + slip])


# ---------------------------------------------------------------------------- learning
def test_non_slippery_table_is_identity():
    models = DynamicsModels(3, [11, 12, 13])
    u, d = slip_data(3, 1000, 0)
    fit(models, np.arange(3), u, d, np.full(3, 1000))
    tab = models.displacement_table()
    assert tab.shape == (3, 2, 3) and tab.dtype == np.int64
    assert (tab == table_for(0)).all()
    pred = models.predict(np.arange(3), u[:, :50])
    assert pred.dtype == np.float64 and pred.shape == (3, 50, 2)
    np.testing.assert_allclose(pred, d[:, :50], atol=0.05)


def test_slip3_then_warm_start_onto_slip2():
    models = DynamicsModels(4, [1, 2, 3, 4])
    u0, d0 = slip_data(4, 1000, np.array([3, 3, 0, 0]), seed=1)
    fit(models, np.arange(4), u0, d0, np.full(4, 1000))
    tab = models.displacement_table()
    assert (tab[:2] == table_for(3)).all()  # slip 3: d = 4u
    assert (tab[2:] == table_for(0)).all()
    # Warm start: retrain the slip-0 lanes (2, 3) on slip-2 data (d = 3u).
    before = models.params.copy()
    u1, d1 = slip_data(2, 1000, 2, seed=2)
    fit(models, np.array([3, 2]), u1, d1, np.array([1000, 1000]))
    tab = models.displacement_table()
    assert (tab[2:] == table_for(2)).all()
    assert (tab[:2] == table_for(3)).all()
    np.testing.assert_array_equal(models.params[:2], before[:2])  # untouched lanes
    assert models.n_fits.tolist() == [1, 1, 2, 2]


def test_fit_with_one_sample_and_empty_batch():
    models = DynamicsModels(2, [5, 6], epochs=2000)
    before = models.params.copy()
    empty = np.zeros((0, 4, 2))
    fit(models, np.array([], dtype=int), empty, empty, np.array([], dtype=int))
    np.testing.assert_array_equal(models.params, before)
    x = np.array([[[1, -1], [0, 0]]])
    fit(models, np.array([1]), x, 2 * x, np.array([1]))  # only the first sample is valid
    np.testing.assert_allclose(models.predict(np.array([1]), x[:, :1]), 2 * x[:, :1], atol=1e-2)
    np.testing.assert_array_equal(models.params[0], before[0])


# ---------------------------------------------------------------------------- independence
def _fit_lanes(lanes, data, n_lanes=12, epochs=30, **kw):
    """Fresh models; fit ``lanes`` together. ``data[lane] = (u, d, count)``."""
    models = DynamicsModels(n_lanes, np.arange(100, 100 + n_lanes), epochs=epochs, **kw)
    n = max(data[ln][0].shape[0] for ln in lanes)
    u = np.zeros((len(lanes), n, 2))
    d = np.zeros((len(lanes), n, 2))
    for i, ln in enumerate(lanes):
        u[i, : data[ln][0].shape[0]], d[i, : data[ln][0].shape[0]] = data[ln][0], data[ln][1]
    fit(models, np.asarray(lanes), u, d, np.array([data[ln][2] for ln in lanes]))
    return models


def _lane_data(n_lanes=12, seed=3):
    rng = np.random.default_rng(seed)
    counts = [40, 7, 95, 1, 6, 13, 60, 95, 33, 2, 88, 50][:n_lanes]
    data = {}
    for ln, c in enumerate(counts):
        u = rng.integers(-1, 2, size=(c + int(rng.integers(0, 5)), 2))
        data[ln] = (u, u * int(rng.integers(1, 5)) + rng.normal(0, 0.1, u.shape), c)
    return data


def test_batch_independence_exact():
    data = _lane_data()
    a = 0
    alone = _fit_lanes([a], data)
    # A together with B (more samples), C (fewer samples); A in the middle of the batch.
    together = _fit_lanes([2, a, 1], data)
    np.testing.assert_array_equal(together.params[a], alone.params[a])
    # ... and inside a big batch (other widths / column positions / phases).
    big = _fit_lanes([5, 3, 11, 2, 9, a, 7, 1, 4, 10, 6, 8], data)
    for ln in (a, 1, 2):
        np.testing.assert_array_equal(big.params[ln], together.params[ln])
    for ln in range(12):
        single = _fit_lanes([ln], data)
        np.testing.assert_array_equal(big.params[ln], single.params[ln])
    assert np.all(np.isfinite(big.params))


def test_batch_independence_full_buffers_many_lanes():
    """Equal counts (one phase) and a stack wider than the 32-column alignment."""
    n_lanes = 40
    u, d = slip_data(n_lanes, 120, np.arange(n_lanes) % 4, seed=4)
    kw = dict(epochs=5)
    big = DynamicsModels(n_lanes, np.arange(n_lanes), **kw)
    fit(big, np.arange(n_lanes), u, d, np.full(n_lanes, 120))
    for ln in (0, 17, 39):
        one = DynamicsModels(n_lanes, np.arange(n_lanes), **kw)
        fit(one, np.array([ln]), u[ln : ln + 1], d[ln : ln + 1], np.array([120]))
        np.testing.assert_array_equal(big.params[ln], one.params[ln])


def test_batch_independence_450_lanes():
    """A stack wider than ATen's grain size (37 x 928 > 32768 weights): still exact."""
    n, cap = 450, 40
    rng = np.random.default_rng(5)
    counts = rng.integers(1, cap + 1, n)
    u = rng.integers(-1, 2, size=(n, cap, 2))
    d = u * rng.integers(1, 5, size=(n, 1, 1))
    big = DynamicsModels(n, np.arange(n), epochs=3)
    fit(big, np.arange(n), u, d, counts)
    for ln in (0, 1, 233, n - 1):
        one = DynamicsModels(n, np.arange(n), epochs=3)
        fit(one, np.array([ln]), u[ln : ln + 1], d[ln : ln + 1], counts[ln : ln + 1])
        np.testing.assert_array_equal(big.params[ln], one.params[ln])


def test_determinism_and_init():
    data = _lane_data()
    m1 = _fit_lanes([0, 1, 2], data)
    m2 = _fit_lanes([0, 1, 2], data)
    np.testing.assert_array_equal(m1.params, m2.params)
    # Initialisation depends on the lane's seed only, not on n_lanes; different seeds differ.
    big = DynamicsModels(5, [7, 8, 9, 10, 11])
    small = DynamicsModels(1, [9])
    np.testing.assert_array_equal(big.params[2], small.params[0])
    assert not np.array_equal(big.params[0], big.params[1])
    h = 12
    w1, b1, w2 = big.params[..., :h], big.params[..., h : 2 * h], big.params[..., 2 * h : 3 * h]
    assert np.abs(w1).max() <= 1 and np.abs(b1).max() <= 1
    assert np.abs(w2).max() <= 1 / np.sqrt(h) and np.abs(big.params[..., 3 * h]).max() <= 0.29
    # Retraining uses a new shuffle (n_fits is part of the RNG key) but stays deterministic.
    u, d = data[0][0][None], data[0][1][None]
    for m in (m1, m2):
        fit(m, np.array([0]), u, d, np.array([data[0][2]]))
    np.testing.assert_array_equal(m1.params, m2.params)


def test_thread_count_does_not_matter():
    data = _lane_data()
    prev = numba.get_num_threads()
    try:
        runs = []
        for n in sorted({1, numba.config.NUMBA_NUM_THREADS}):
            numba.set_num_threads(n)
            runs.append(_fit_lanes(list(range(12)), data, epochs=10).params)
    finally:
        numba.set_num_threads(prev)
    np.testing.assert_array_equal(runs[0], runs[-1])


def test_training_matches_torch_optim_adam():
    """Full loop (shuffle, partial minibatch, Adam, warm start with fresh Adam) vs the module,
    torch.autograd and torch.optim.Adam (float32)."""
    seed, n, bs, epochs = 42, 20, 6, 3  # minibatches of 6, 6, 6, 2
    rng = np.random.default_rng(9)
    u = rng.integers(-1, 2, size=(1, n, 2)).astype(np.float64)
    d = 3 * u + rng.normal(0, 0.2, size=u.shape)
    models = DynamicsModels(1, [seed], epochs=epochs, batch_size=bs)
    net = models.module(0)
    xs, ts = torch.tensor(u[0], dtype=torch.float32), torch.tensor(d[0], dtype=torch.float32)
    for fit_no in range(2):
        fit(models, np.array([0]), u, d, np.array([n]))
        opt = torch.optim.Adam(net.parameters(), lr=1e-3, betas=(BETA1, BETA2), eps=ADAM_EPS)
        shuffle = np.random.default_rng([seed, 1, fit_no])
        for _ in range(epochs):
            perm = shuffle.permutation(n)
            for s in range(0, n, bs):
                idx = torch.from_numpy(perm[s : s + bs])
                opt.zero_grad()
                net.loss(xs[idx], ts[idx], torch.ones(len(idx), 2, dtype=bool)).backward()
                opt.step()
        np.testing.assert_allclose(models.params[0], net.stack(), rtol=1e-5, atol=5e-7)


# ------------------------------------------------------------------- against torch, state, errors
def test_state_dict_round_trip():
    data = _lane_data()
    m1 = _fit_lanes([0, 1], data)
    sd = m1.state_dict()
    assert all(isinstance(val, np.ndarray) for val in sd.values())
    m2 = DynamicsModels(12, np.arange(100, 112), epochs=30)
    m2.load_state_dict(sd)
    np.testing.assert_array_equal(m2.displacement_table(), m1.displacement_table())
    np.testing.assert_array_equal(m2.displacement_table([1, 0]), m1.displacement_table()[[1, 0]])
    u, dd = data[2][0][None], data[2][1][None]
    for m in (m1, m2):
        fit(m, np.array([0]), u, dd, np.array([data[2][2]]))
    np.testing.assert_array_equal(m2.params, m1.params)
    with pytest.raises(ValueError, match="params must have shape"):
        DynamicsModels(3, [0, 1, 2], epochs=30).load_state_dict(sd)
    with pytest.raises(ValueError, match="hidden"):
        DynamicsModels(12, np.arange(12), hidden=8, epochs=30).load_state_dict(sd)


def test_bad_inputs_raise():
    models = DynamicsModels(3, [0, 1, 2])
    x = np.zeros((2, 10, 2))
    lanes, counts = np.array([0, 1]), np.array([5, 10])
    cases = [
        ((np.array([0, 3]), x, x, counts), "out of range"),
        ((np.array([-1, 0]), x, x, counts), "out of range"),
        ((np.array([1, 1]), x, x, counts), "distinct"),
        ((np.array([[0, 1]]), x, x, counts), "lanes must be a 1-d"),
        ((lanes, x, np.zeros((2, 9, 2)), counts), "!= targets shape"),
        ((lanes, np.zeros((2, 10, 3)), np.zeros((2, 10, 3)), counts), r"\(2, N, 2\)"),
        ((lanes, x[:1], x[:1], counts), r"\(2, N, 2\)"),
        ((lanes, x, x, np.array([5])), "counts must have shape"),
        ((lanes, x, x, np.array([0, 10])), r"counts must be in \[1, N=10\]"),
        ((lanes, x, x, np.array([5, 11])), r"counts must be in \[1, N=10\]"),
        ((lanes, x, x, np.array([5.5, 10])), "counts must contain integers"),
        ((lanes, np.full((2, 10, 2), np.nan), x, counts), "inputs must be finite"),
        ((lanes, x.astype(str), x, counts), "float or int"),
    ]
    for args, msg in cases:
        with pytest.raises(ValueError, match=msg):
            fit(models, *args)
    with pytest.raises(ValueError, match="out of range"):
        models.predict(np.array([5]), np.zeros((1, 3, 2)))
    with pytest.raises(ValueError, match=r"\(1, N, 2\)"):
        models.predict(np.array([0]), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="out of range"):
        models.displacement_table(np.array([3]))
    with pytest.raises(ValueError, match="seeds must have shape"):
        DynamicsModels(3, [0, 1])
    with pytest.raises(ValueError, match="non-negative"):
        DynamicsModels(2, [0, -1])
    with pytest.raises(ValueError, match="batch_size"):
        DynamicsModels(2, [0, 1], batch_size=0)
    with pytest.raises(ValueError, match="lr"):
        DynamicsModels(2, [0, 1], lr=-1.0)
