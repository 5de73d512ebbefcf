"""Learned dynamics model of the shield (paper §3.4, §5; Table 3; SPEC §3).

One small network per state dimension (row, col): ``f_j`` maps the intended displacement
``u in {-1, 0, 1}`` along ``j`` to the predicted displacement along ``j`` (real; the caller rounds).
Table 3: 1-12-1 (12 ReLU hidden units, linear output), Adam lr 1e-3, MSE loss, minibatch 6,
100 epochs over the buffer, buffer = last 1000 samples (FIFO, kept by the caller).

:class:`DynamicsModels` holds the models of many robots ("lanes").  All lanes due for
(re)training are trained together: the weights of all ``n_lanes * n_dims`` networks form one
stack (one column per network) and each minibatch index is ONE vectorised step for all of them,
with hand-written forward/backward and hand-written Adam (no autograd, no ``torch.optim``).

Design choices:

* Independence of the batch: the loss is the SUM of the networks' own MSEs (each gradient is the
  network's own); Adam is elementwise; a lane's shuffle comes from its own
  ``np.random.default_rng([seed, 1, n_fits])`` (one permutation per epoch, shared by its
  networks; last minibatch may be smaller, averaged over its own size, as without ``drop_last``).
  Lanes with fewer samples run fewer minibatches per epoch: lanes are sorted by that number, so
  the active networks are a prefix of the stack and the others are not touched at all (no
  gradient, no moment update, no weight update); each network has its own Adam step count.
* Bit-exact: a lane's weights do not depend on the batch (tested with ``==``).  All kernels are
  elementwise IEEE arithmetic; sums use pairwise in-place adds (``torch.sum``'s order depends on
  the tensor width); ``sqrt`` (not correctly rounded when vectorised) always runs over the whole
  second-moment stack, padded to a multiple of 32 columns, so no element falls in a scalar tail.
* Warm start: ``fit`` continues from the current weights with a FRESH Adam state (zero moments,
  step 0), as if a new optimiser were built at every retraining.
* float32 weights and arithmetic (a 200-lane round: ~2 s, float64 ~3.4 s; ample for a few cells).
* ``fit`` runs with ``torch.set_num_threads(1)`` and ``torch.set_flush_denormal(True)``, restoring
  both: on these tiny kernels 2 threads made a step ~2x slower, and one thread makes results
  independent of the caller's thread count (tested 1 vs 2); denormals (decaying moments of
  dead-ReLU weights) made it ~1.4x slower.  Adam's ``v`` is kept >= ``V_FLOOR`` because
  ``sqrt(0)`` is a slow path; its effect on a step is < 1e-5 relative to ``eps``.
* Init per lane from ``np.random.default_rng([seed, 0])`` like ``nn.Linear``:
  U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights and biases, independent of ``n_lanes``.
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch

__all__ = ["DynamicsModels", "benchmark_retraining"]

BETA1 = 0.9
BETA2 = 0.999
ADAM_EPS = 1e-8
V_FLOOR = 1e-30  # lower bound of Adam's v (float32-normal); see the module docstring
_DTYPE = torch.float32
_ALIGN = 32  # net-axis padding: the unroll of ATen's vectorised loop (2 x 16 floats, AVX-512)
_threshold_backward = torch.ops.aten.threshold_backward.grad_input


def _as_int_array(a, name: str, ndim: int) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim != ndim:
        raise ValueError(f"{name} must be a {ndim}-d integer array, got shape {arr.shape}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        if not np.issubdtype(arr.dtype, np.floating) or not np.all(arr == np.round(arr)):
            raise ValueError(f"{name} must contain integers, got dtype {arr.dtype}")
    return arr.astype(np.int64)


def _flush_denormal_enabled() -> bool:
    """Whether this thread flushes denormals (probe: the smallest double times 1)."""
    return torch.tensor(5e-324, dtype=torch.float64).mul(1.0).item() == 0.0


def _tree_sum_views(buf: torch.Tensor, dim: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """(dst, src) view pairs; ``dst.add_(src)`` in order sums ``buf`` along ``dim`` into index 0.

    Pairwise in-place adds instead of ``torch.sum``: the accumulation order of ATen's reduction
    kernels depends on the width of the tensor, these elementwise adds do not.
    """
    pairs = []
    n = buf.shape[dim]
    while n > 1:
        half = n // 2
        pairs.append((buf.narrow(dim, 0, half), buf.narrow(dim, n - half, half)))
        n -= half
    return pairs


class _Phase:
    """Views and scratch buffers for a step of the first ``ka`` (active) networks of the stack.

    ``p, m, v, d``: (n_par, K) stacks of weights, Adam moments and Adam denominator; one
    column per network, rows ``w1[0:H], b1[H:2H], w2[2H:3H], b2[3H]``.
    """

    def __init__(self, ka: int, hidden: int, bs: int, p, m, v, d):
        h = hidden
        self.ka = ka
        self.p, self.m, self.v, self.d = p[:, :ka], m[:, :ka], v[:, :ka], d[:, :ka]
        self.w1, self.b1, self.w2 = self.p[:h], self.p[h : 2 * h], self.p[2 * h : 3 * h]
        self.w2b2 = self.p[2 * h :]
        n_par = p.shape[0]
        dt = p.dtype
        self.v_floor = torch.tensor((1.0 - BETA2) * V_FLOOR, dtype=dt)
        self.beta2 = torch.tensor(BETA2, dtype=dt)
        self.haug = torch.ones(bs, h + 1, ka, dtype=dt)  # [relu(z); 1]
        self.h = self.haug[:, :h]
        self.tmp = torch.empty(bs, h + 1, ka, dtype=dt)  # h * w2, summed in place into row 0
        self.y = self.tmp[:, 0]
        self.y_sum = _tree_sum_views(self.tmp, 1)
        self.dy = torch.empty(bs, ka, dtype=dt)
        self.dy3 = self.dy[:, None, :]
        self.ps = torch.empty(bs, n_par, ka, dtype=dt)  # per-sample gradients, summed into [0]
        self.ps_w1, self.ps_b1 = self.ps[:, :h], self.ps[:, h : 2 * h]
        self.ps_w2b2 = self.ps[:, 2 * h :]
        self.g = self.ps[0]
        self.g_sum = _tree_sum_views(self.ps, 0)

    def grad(self, x3, negwt, wt2) -> None:
        """Gradient of sum_n mean-squared-error_n into ``self.g`` (overwritten by the next call).

        ``x3``: (bs, 1, ka) inputs; ``wt2``: (bs, ka) = 2 / minibatch size (0 for padding);
        ``negwt`` = -wt2 * target.
        """
        torch.addcmul(self.b1, x3, self.w1, out=self.h)  # z = x w1 + b1   (bs, H, ka)
        self.h.clamp_min_(0.0)  # h = relu(z)
        torch.mul(self.haug, self.w2b2, out=self.tmp)
        for dst, src in self.y_sum:  # y = h . w2 + b2
            dst.add_(src)
        torch.addcmul(negwt, wt2, self.y, out=self.dy)  # dL/dy = wt2 * (y - t)
        torch.mul(self.dy3, self.w2, out=self.ps_b1)  # dL/dh
        _threshold_backward(self.ps_b1, self.h, 0.0, grad_input=self.ps_b1)  # dL/dz = dL/db1
        torch.mul(self.ps_b1, x3, out=self.ps_w1)  # dL/dw1
        torch.mul(self.dy3, self.haug, out=self.ps_w2b2)  # dL/dw2, dL/db2
        for dst, src in self.g_sum:  # g = sum over the minibatch
            dst.add_(src)

    def adam(self, k1, k2, v_full, d_full) -> None:
        """Adam step; ``k1 = bc1 / (lr sqrt(bc2))``, ``k2 = eps bc1 / lr`` per network (1, ka).

        p -= lr/bc1 * m / (sqrt(v)/sqrt(bc2) + eps)  ==  p -= m / (sqrt(v) k1 + k2).
        """
        self.m.lerp_(self.g, 1.0 - BETA1)
        # v <- b2 v + (1 - b2) (g^2 + V_FLOOR): keeps v >= V_FLOOR > 0 (sqrt(0) is a slow path)
        torch.addcmul(self.v_floor, self.v, self.beta2, out=self.v)
        self.v.addcmul_(self.g, self.g, value=1.0 - BETA2)
        torch.sqrt(v_full, out=d_full)  # full width, no scalar tail: see module docstring
        torch.addcmul(k2, self.d, k1, out=self.d)
        self.p.addcdiv_(self.m, self.d, value=-1.0)


class DynamicsModels:
    """n_lanes independent models, each with n_dims=2 one-input networks 1-hidden-1."""

    @classmethod
    def from_config(cls, seeds, model_cfg) -> DynamicsModels:
        """One model per seed with the hyperparameters of ``conf/model/``."""
        return cls(len(seeds), seeds, hidden=model_cfg.hidden, lr=model_cfg.learning_rate,
                   batch_size=model_cfg.batch_size, epochs=model_cfg.epochs)  # fmt: skip

    def __init__(
        self,
        n_lanes: int,
        seeds: np.ndarray | list[int],
        hidden: int = 12,
        lr: float = 1e-3,
        batch_size: int = 6,
        epochs: int = 100,
        n_dims: int = 2,
    ):
        for name, val in (
            ("n_lanes", n_lanes),
            ("hidden", hidden),
            ("batch_size", batch_size),
            ("epochs", epochs),
            ("n_dims", n_dims),
        ):
            if isinstance(val, bool) or not isinstance(val, int | np.integer) or val < 1:
                raise ValueError(f"{name} must be a positive integer, got {val!r}")
        if not (isinstance(lr, float | int | np.floating) and math.isfinite(lr) and lr > 0):
            raise ValueError(f"lr must be a positive finite number, got {lr!r}")
        seeds_arr = _as_int_array(seeds, "seeds", 1)
        if seeds_arr.shape != (n_lanes,):
            raise ValueError(f"seeds must have shape ({n_lanes},), got {seeds_arr.shape}")
        if np.any(seeds_arr < 0):
            raise ValueError("seeds must be non-negative")
        self.n_lanes, self.hidden, self.lr = int(n_lanes), int(hidden), float(lr)
        self.batch_size, self.epochs, self.n_dims = int(batch_size), int(epochs), int(n_dims)
        self.n_par = 3 * self.hidden + 1
        self.seeds = seeds_arr
        self.n_fits = np.zeros(self.n_lanes, dtype=np.int64)
        self.params = np.stack([self._init_lane(int(s)) for s in seeds_arr])  # (L, D, n_par)

    # ------------------------------------------------------------------ init / state
    def _init_lane(self, seed: int) -> np.ndarray:
        rng = np.random.default_rng([seed, 0])
        h = self.hidden
        out = np.empty((self.n_dims, self.n_par), dtype=np.float32)
        b_out = 1.0 / math.sqrt(h)
        for j in range(self.n_dims):
            out[j, :h] = rng.uniform(-1.0, 1.0, h)  # w1, fan_in = 1
            out[j, h : 2 * h] = rng.uniform(-1.0, 1.0, h)  # b1
            out[j, 2 * h : 3 * h] = rng.uniform(-b_out, b_out, h)  # w2, fan_in = H
            out[j, 3 * h] = rng.uniform(-b_out, b_out)  # b2
        return out

    def state_dict(self) -> dict:
        """Numpy arrays; ``params``: float32 (n_lanes, n_dims, 3H+1), each [w1, b1, w2, b2]."""
        return {
            "params": self.params.copy(),
            "n_fits": self.n_fits.copy(),
            "seeds": self.seeds.copy(),
            "hidden": np.array(self.hidden),
            "lr": np.array(self.lr),
            "batch_size": np.array(self.batch_size),
            "epochs": np.array(self.epochs),
            "n_dims": np.array(self.n_dims),
        }

    def load_state_dict(self, d: dict) -> None:
        missing = {"params", "n_fits", "seeds"} - set(d)
        if missing:
            raise ValueError(f"state dict lacks keys {sorted(missing)}")
        for key in ("hidden", "lr", "batch_size", "epochs", "n_dims"):
            if key in d and np.asarray(d[key]).item() != getattr(self, key):
                raise ValueError(
                    f"state dict has {key}={np.asarray(d[key]).item()}, "
                    f"model has {getattr(self, key)}"
                )
        params = np.asarray(d["params"], dtype=np.float32)
        if params.shape != self.params.shape:
            raise ValueError(f"params must have shape {self.params.shape}, got {params.shape}")
        if not np.all(np.isfinite(params)):
            raise ValueError("params must be finite")
        n_fits = _as_int_array(d["n_fits"], "n_fits", 1)
        seeds = _as_int_array(d["seeds"], "seeds", 1)
        if n_fits.shape != (self.n_lanes,) or seeds.shape != (self.n_lanes,):
            raise ValueError(f"n_fits and seeds must have shape ({self.n_lanes},)")
        self.params, self.n_fits, self.seeds = params.copy(), n_fits.copy(), seeds.copy()

    # ------------------------------------------------------------------ validation
    def _check_lanes(self, lanes) -> np.ndarray:
        lanes = _as_int_array(lanes, "lanes", 1)
        if lanes.size and (lanes.min() < 0 or lanes.max() >= self.n_lanes):
            raise ValueError(f"lane index out of range [0, {self.n_lanes}): {lanes.tolist()}")
        return lanes

    def _check_samples(self, arr, name: str, n_batch: int) -> np.ndarray:
        a = np.asarray(arr)
        if a.ndim != 3 or a.shape[0] != n_batch or a.shape[2] != self.n_dims:
            raise ValueError(f"{name} must have shape ({n_batch}, N, {self.n_dims}), got {a.shape}")
        if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
            raise ValueError(f"{name} must be a float or int array, got dtype {a.dtype}")
        a = a.astype(np.float64)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite")
        return a

    # ------------------------------------------------------------------ training
    def fit(
        self, lanes: np.ndarray, inputs: np.ndarray, targets: np.ndarray, counts: np.ndarray
    ) -> None:
        """(Re)train ``lanes`` together, warm-started from their current weights.

        ``inputs``/``targets``: (B, N, n_dims), the first ``counts[b]`` samples of row b valid.
        """
        lanes = self._check_lanes(lanes)
        n_b = lanes.size
        if len(np.unique(lanes)) != n_b:
            raise ValueError(f"lanes must be distinct, got {lanes.tolist()}")
        x = self._check_samples(inputs, "inputs", n_b)
        t = self._check_samples(targets, "targets", n_b)
        if x.shape != t.shape:
            raise ValueError(f"inputs shape {x.shape} != targets shape {t.shape}")
        counts = _as_int_array(counts, "counts", 1)
        if counts.shape != (n_b,):
            raise ValueError(f"counts must have shape ({n_b},), got {counts.shape}")
        if n_b == 0:
            return
        n_cap = x.shape[1]
        if counts.min() < 1 or counts.max() > n_cap:
            raise ValueError(f"counts must be in [1, N={n_cap}], got {counts.tolist()}")

        prev_threads = torch.get_num_threads()
        prev_flush = _flush_denormal_enabled()
        try:
            torch.set_num_threads(1)
            torch.set_flush_denormal(True)
            with torch.inference_mode():
                self._fit_sorted(lanes, x, t, counts)
        finally:
            torch.set_flush_denormal(prev_flush)
            torch.set_num_threads(prev_threads)
        self.n_fits[lanes] += 1

    def _fit_sorted(self, lanes, x, t, counts) -> None:
        bs, n_dims, h = self.batch_size, self.n_dims, self.hidden
        n_mb = -(-counts // bs)  # minibatches per epoch, per lane
        order = np.argsort(-n_mb, kind="stable")  # active lanes are always a prefix
        lanes, x, t, counts, n_mb = lanes[order], x[order], t[order], counts[order], n_mb[order]
        n_b, n_cap = x.shape[:2]
        k = n_b * n_dims  # networks; column c = lane_position * n_dims + dim
        k_pad = -(-k // _ALIGN) * _ALIGN
        mb_max = int(n_mb[0])
        n_slots = mb_max * bs  # sample slots per epoch (padded)
        n_act = n_dims * (n_mb[None, :] > np.arange(mb_max)[:, None]).sum(1)  # (mb_max,)
        cuts = [0, *(np.flatnonzero(np.diff(n_act)) + 1).tolist(), mb_max]
        phases = [(cuts[i], cuts[i + 1], int(n_act[cuts[i]])) for i in range(len(cuts) - 1)]

        # wt2[i, s, c] = 2 / size of the lane's i-th minibatch, at slot s (0 for padding).
        pos = np.arange(n_slots)
        last = (n_mb - 1) * bs
        size = np.where(pos[None, :] < last[:, None], bs, (counts - last)[:, None])
        wt2 = np.where(pos[None, :] < counts[:, None], 2.0 / size, 0.0)  # (B, slots)
        wt2 = np.repeat(wt2.T, n_dims, axis=1)  # (slots, K)
        wt2_t = torch.from_numpy(wt2).to(_DTYPE).view(mb_max, bs, k)
        # Adam: k1 = bc1 / (lr sqrt(bc2)), k2 = eps bc1 / lr, tabulated by step count (1-based).
        steps = np.arange(self.epochs * mb_max + 1, dtype=np.float64)
        bc1, bc2 = 1.0 - BETA1**steps, 1.0 - BETA2**steps
        with np.errstate(divide="ignore", invalid="ignore"):
            k1_tab = torch.from_numpy(bc1 / (self.lr * np.sqrt(bc2))).to(_DTYPE)
        k2_tab = torch.from_numpy(ADAM_EPS / self.lr * bc1).to(_DTYPE)
        mb_col = torch.from_numpy(np.repeat(n_mb, n_dims))  # (K,)
        step0 = torch.arange(1, mb_max + 1)[:, None].expand(mb_max, k)  # (mb_max, K)
        step = torch.empty(mb_max, k, dtype=torch.int64)
        k1 = torch.empty(mb_max, 1, k, dtype=_DTYPE)
        k2 = torch.empty(mb_max, 1, k, dtype=_DTYPE)

        # Samples: table[0] = inputs, table[1] = -targets, rows b * N + n.
        table = torch.from_numpy(np.stack([x, -t]).reshape(2, n_b * n_cap, n_dims)).to(_DTYPE)
        rngs = [
            np.random.default_rng([int(self.seeds[ln]), 1, int(self.n_fits[ln])]) for ln in lanes
        ]
        perm = np.zeros((n_b, n_slots), dtype=np.int64)  # padding slots use sample 0
        perm_t = torch.from_numpy(perm)
        offsets = torch.arange(0, n_b * n_cap, n_cap)[None, :]
        flat = torch.empty(n_slots, n_b, dtype=torch.int64)
        data = torch.empty(2, n_slots * n_b, n_dims, dtype=_DTYPE)
        xe = data[0].view(mb_max, bs, 1, k)
        negwt = data[1].view(mb_max, bs, k)

        p = torch.zeros(self.n_par, k_pad, dtype=_DTYPE)
        p[:, :k] = torch.from_numpy(self.params[lanes].reshape(k, self.n_par).T)
        m, d = torch.zeros_like(p), torch.zeros_like(p)
        v = torch.ones_like(p)  # padding columns stay 1 (sqrt of 0 is a slow path)
        v[:, :k] = V_FLOOR
        work = {ka: _Phase(ka, h, bs, p, m, v, d) for ka in {ph[2] for ph in phases}}
        for epoch in range(self.epochs):
            for b, rng in enumerate(rngs):
                perm[b, : counts[b]] = rng.permutation(counts[b])
            torch.add(perm_t.T, offsets, out=flat)
            torch.index_select(table, 1, flat.view(-1), out=data)
            negwt.mul_(wt2_t)
            torch.add(step0, mb_col, alpha=epoch, out=step)  # Adam step of each net
            torch.take(k1_tab, step, out=k1.view(mb_max, k))
            torch.take(k2_tab, step, out=k2.view(mb_max, k))
            for i0, i1, ka in phases:
                ph = work[ka]
                for xi, ni, wi, k1i, k2i in zip(
                    xe[i0:i1, :, :, :ka].unbind(0),
                    negwt[i0:i1, :, :ka].unbind(0),
                    wt2_t[i0:i1, :, :ka].unbind(0),
                    k1[i0:i1, :, :ka].unbind(0),
                    k2[i0:i1, :, :ka].unbind(0),
                    strict=True,
                ):
                    ph.grad(xi, ni, wi)
                    ph.adam(k1i, k2i, v, d)
        self.params[lanes] = p[:, :k].T.numpy().reshape(n_b, n_dims, self.n_par)

    # ------------------------------------------------------------------ inference
    def predict(self, lanes: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Predicted displacements, float (B, M, n_dims), for inputs (B, M, n_dims)."""
        lanes = self._check_lanes(lanes)
        x = self._check_samples(inputs, "inputs", lanes.size)
        h = self.hidden
        w = self.params[lanes][:, None].astype(np.float64)  # (B, 1, D, n_par)
        z = x[..., None] * w[..., :h] + w[..., h : 2 * h]
        return (np.maximum(z, 0.0) * w[..., 2 * h : 3 * h]).sum(-1) + w[..., 3 * h]

    def displacement_table(self, lanes: np.ndarray | None = None) -> np.ndarray:
        """int64 (B, n_dims, 3): round(f_j(u)) for u = -1, 0, 1 at index u + 1."""
        lanes = np.arange(self.n_lanes) if lanes is None else self._check_lanes(lanes)
        u = np.broadcast_to(np.array([-1.0, 0.0, 1.0])[None, :, None], (lanes.size, 3, self.n_dims))
        return np.rint(self.predict(lanes, u)).astype(np.int64).transpose(0, 2, 1).copy()


def benchmark_retraining(n_lanes: int = 200, n_samples: int = 1000, repeats: int = 1) -> float:
    """Seconds per batched retraining round of ``n_lanes`` lanes (best of ``repeats``)."""
    rng = np.random.default_rng(0)
    models = DynamicsModels(n_lanes, np.arange(n_lanes))
    u = rng.integers(-1, 2, size=(n_lanes, n_samples, 2))
    slip = rng.integers(0, 4, size=(n_lanes, 1, 1))
    d = u * (1 + slip)
    counts = np.full(n_lanes, n_samples)
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        models.fit(np.arange(n_lanes), u, d, counts)
        best = min(best, time.perf_counter() - t0)
    return best
