"""The compiled training loop's pieces (method §3): an Adam step against torch.autograd and
torch.optim.Adam, denormal moments, and NumPy's permutation reproduced."""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from ffrepro.agents.dynamics_model import ADAM_EPS, BETA1, BETA2
from ffrepro.agents.dynamics_net import DynamicsNets
from ffrepro.kernels import model as kernel


def _adam_columns(k1_k2_step: int, lr: float = 1e-3):
    """Adam's bias corrections as the kernel takes them: p -= m / (sqrt(v) k1 + k2)."""
    bc1, bc2 = 1 - BETA1**k1_k2_step, 1 - BETA2**k1_k2_step
    return bc1 / (lr * np.sqrt(bc2)), ADAM_EPS * bc1 / lr


def test_kernel_steps_match_autograd_and_torch_adam():
    """``adam_step``, step after step, vs DynamicsNets + torch.autograd + torch.optim.Adam
    (float64): partial minibatches (empty slots hold junk), zero inputs, untouched columns."""
    h, bs, ka, width = 5, 4, 7, 10  # columns ka.. are not trained
    gen = torch.Generator().manual_seed(0)
    stack = torch.randn(width, 3 * h + 1, generator=gen, dtype=torch.float64)
    net = DynamicsNets(stack[:ka], dtype=torch.float64)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3, betas=(BETA1, BETA2), eps=ADAM_EPS)
    p = stack.numpy().T.copy()  # (3h+1, width): one column per network
    m, v, g = np.zeros_like(p), np.zeros_like(p), np.zeros_like(p)
    hid, y, dy = np.zeros((h, width)), np.zeros(width), np.zeros(width)
    sizes = np.array([4, 4, 3, 1, 2, 4, 4, 4, 4, 4])  # valid samples of each column's minibatch
    valid = np.arange(bs)[:, None] < sizes[None, :]
    wt = np.where(valid, 2.0 / sizes, 0.0)
    for step in range(1, 6):
        x = torch.randn(bs, width, generator=gen, dtype=torch.float64).numpy()
        t = torch.randn(bs, width, generator=gen, dtype=torch.float64).numpy()
        x[0, 0] = 0.0
        k1, k2 = (np.full(width, c) for c in _adam_columns(step))
        kernel.adam_step(p, m, v, x, t, wt, ka, h, BETA1, BETA2, k1, k2, hid, g, y, dy)
        opt.zero_grad()
        sl = np.s_[:, :ka]
        net.loss(*(torch.from_numpy(a[sl]) for a in (x, t, valid))).backward()
        opt.step()
        np.testing.assert_allclose(p[:, :ka].T, net.stack(), rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(p[:, ka:], stack.numpy().T[:, ka:])


def test_moments_below_the_smallest_normal_become_zero():
    """A dead unit's first moment decays by beta1 per step: 1.2e-38 * 0.9 would be denormal."""
    h, tiny = 1, np.finfo(np.float32).tiny
    p = np.array([[-1.0], [-1.0], [0.5], [0.0]], np.float32)  # w1, b1, w2, b2: relu(-x - 1) = 0
    m = np.array([[tiny], [tiny], [0.0], [0.0]], np.float32)
    v = np.zeros_like(m)
    x, t, wt = (np.full((1, 1), val, np.float32) for val in (1.0, 0.0, 2.0))
    k1, k2 = (np.full(1, c, np.float32) for c in _adam_columns(1))
    scratch = np.zeros((4, 1), np.float32), np.zeros((1,), np.float32), np.zeros(1, np.float32)
    kernel.adam_step(p, m, v, x, t, wt, 1, h, BETA1, BETA2, k1, k2, np.zeros((1, 1), np.float32),
                     *scratch)  # fmt: skip
    assert m[0, 0] == 0.0 and m[1, 0] == 0.0  # 0.9 * tiny flushed
    assert p[0, 0] == -1.0 and p[1, 0] == -1.0  # no gradient through the dead unit
    # dL/db2 = 2 (y - t) = 2 * b2 = 0: the output bias has a zero gradient too
    assert p[3, 0] == 0.0


@settings(max_examples=40, deadline=None)
@given(
    key=st.lists(st.integers(0, 2**32 - 1), min_size=1, max_size=3),
    sizes=st.lists(st.integers(1, 4) | st.integers(1, 1100), min_size=1, max_size=4),
    odd=st.booleans(),
)
def test_shuffle_is_numpy_permutation(key, sizes, odd):
    """The kernel's shuffles are ``Generator.permutation``'s, call after call (state carried,
    including a 32-bit half left over by an earlier draw)."""
    ref = np.random.default_rng(key)
    if odd:
        ref.integers(0, 5)  # one 32-bit draw: half of a 64-bit output is buffered
    states = kernel.pcg64_states([ref])
    out = np.zeros(max(sizes), np.int64)
    for n in sizes:
        kernel.permutation(states, 0, out, n)
        np.testing.assert_array_equal(out[:n], ref.permutation(n))
