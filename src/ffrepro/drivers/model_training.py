"""Training the dynamics models of many lanes at once (paper Table 3; method §3).

:func:`fit` (re)trains the lanes due together with the compiled loop
:func:`ffrepro.kernels.model.train`, which runs the same forward, backward and Adam step
(``torch.optim.Adam``'s update) for every network of
:class:`~ffrepro.agents.dynamics_model.DynamicsModels` at once, and is tested step by step against
``torch.autograd`` and ``torch.optim.Adam`` on :class:`~ffrepro.agents.dynamics_net.DynamicsNets`.
Training does not import torch.

Design choices:

* Independence of the batch: the loss is the SUM of the networks' own MSEs (each gradient is the
  network's own); Adam is elementwise; a lane's shuffle is
  ``np.random.default_rng([seed, 1, n_fits]).permutation`` (one permutation per epoch, shared by
  its networks; last minibatch may be smaller, averaged over its own size, as without
  ``drop_last``). Lanes with fewer samples run fewer minibatches per epoch and their networks are
  not touched in the others (no gradient, no moment update, no weight update); each network has
  its own Adam step count.
* Bit-exact: a lane's weights do not depend on the batch (tested with ``==``): each network is a
  fixed sequence of IEEE float32 operations (no fast-math, no sum across networks), whatever its
  column, block or batch.
* Warm start: ``fit`` continues from the current weights with a FRESH Adam state (zero moments,
  step 0), as if a new optimiser were built at every retraining.
* float32 weights and arithmetic, one thread: a 200-lane round takes ~0.5 s (the torch version
  this replaced: ~2 s); results do not depend on any thread count.
* Adam's moments are set to 0 when they fall below float32's smallest normal number (1.2e-38):
  the first moment of a dead ReLU unit decays geometrically into denormals, whose arithmetic made
  a round ~4x slower. A step they would have made is below 1e-30 (they are divided by at least
  ``eps``), far under a weight's rounding.
"""

from __future__ import annotations

import numpy as np

from ffrepro.agents.dynamics_model import ADAM_EPS, BETA1, BETA2, DynamicsModels, as_int_array
from ffrepro.kernels import model as kernel

__all__ = ["fit"]

BLOCK = 80  # networks trained side by side (their state stays in the L1/L2 cache)


def fit(
    models: DynamicsModels,
    lanes: np.ndarray,
    inputs: np.ndarray,
    targets: np.ndarray,
    counts: np.ndarray,
) -> None:
    """(Re)train ``lanes`` of ``models`` together, warm-started from their current weights.

    ``inputs``/``targets``: (B, N, n_dims), the first ``counts[b]`` samples of row b valid.
    """
    lanes = models.check_lanes(lanes)
    n_b = lanes.size
    if len(np.unique(lanes)) != n_b:
        raise ValueError(f"lanes must be distinct, got {lanes.tolist()}")
    x = models.check_samples(inputs, "inputs", n_b)
    t = models.check_samples(targets, "targets", n_b)
    if x.shape != t.shape:
        raise ValueError(f"inputs shape {x.shape} != targets shape {t.shape}")
    counts = as_int_array(counts, "counts", 1)
    if counts.shape != (n_b,):
        raise ValueError(f"counts must have shape ({n_b},), got {counts.shape}")
    if n_b == 0:
        return
    n_cap = x.shape[1]
    if counts.min() < 1 or counts.max() > n_cap:
        raise ValueError(f"counts must be in [1, N={n_cap}], got {counts.tolist()}")

    _fit_sorted(models, lanes, x, t, counts)
    models.n_fits[lanes] += 1


def _fit_sorted(models: DynamicsModels, lanes, x, t, counts) -> None:
    bs, lr, epochs = models.batch_size, models.lr, models.epochs
    n_mb = -(-counts // bs)  # minibatches per epoch, per lane
    order = np.argsort(-n_mb, kind="stable")  # the kernel's active lanes are a prefix
    lanes, x, t, counts = lanes[order], x[order], t[order], counts[order]
    # Adam: k1 = bc1 / (lr sqrt(bc2)), k2 = eps bc1 / lr, tabulated by step count (1-based).
    steps = np.arange(epochs * int(n_mb.max()) + 1, dtype=np.float64)
    bc1, bc2 = 1.0 - BETA1**steps, 1.0 - BETA2**steps
    with np.errstate(divide="ignore", invalid="ignore"):
        k1 = (bc1 / (lr * np.sqrt(bc2))).astype(np.float32)
    k2 = (ADAM_EPS / lr * bc1).astype(np.float32)
    rng = kernel.pcg64_states(
        [np.random.default_rng([int(models.seeds[ln]), 1, int(models.n_fits[ln])]) for ln in lanes]
    )
    params = models.params[lanes]
    kernel.train(
        params, x.astype(np.float32), t.astype(np.float32), counts, rng, epochs, bs,
        BETA1, BETA2, k1, k2, BLOCK,
    )  # fmt: skip
    models.params[lanes] = params
