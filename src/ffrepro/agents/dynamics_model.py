"""Learned dynamics model of the shield (paper §3.4, §5; Table 3; method §3).

One small network per state dimension (row, col): ``f_j`` maps the intended displacement
``u in {-1, 0, 1}`` along ``j`` to the predicted displacement along ``j`` (real; the caller rounds).
Table 3: 1-12-1 (12 ReLU hidden units, linear output), Adam lr 1e-3, MSE loss, minibatch 6,
100 epochs over the buffer, buffer = last 1000 samples (FIFO, kept by the caller).

:class:`DynamicsModels` holds the models of many robots ("lanes"): their weights, seeds and
retraining counts, and what a model predicts. The networks are defined in PyTorch,
:class:`ffrepro.agents.dynamics_net.DynamicsNets` (:meth:`DynamicsModels.module` gives a lane's
networks as that module). Training them is :func:`ffrepro.drivers.model_training.fit`, which runs
the compiled loop for all lanes due at once.

Init per lane from ``np.random.default_rng([seed, 0])`` like ``nn.Linear``:
U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights and biases, independent of ``n_lanes``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["DynamicsModels"]

# Adam (Table 3) with the defaults of torch.optim.Adam
BETA1 = 0.9
BETA2 = 0.999
ADAM_EPS = 1e-8


def as_int_array(a, name: str, ndim: int) -> np.ndarray:
    """``a`` as an int64 array of ``ndim`` dimensions (else ``ValueError`` naming ``name``)."""
    arr = np.asarray(a)
    if arr.ndim != ndim:
        raise ValueError(f"{name} must be a {ndim}-d integer array, got shape {arr.shape}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        if not np.issubdtype(arr.dtype, np.floating) or not np.all(arr == np.round(arr)):
            raise ValueError(f"{name} must contain integers, got dtype {arr.dtype}")
    return arr.astype(np.int64)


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
        seeds_arr = as_int_array(seeds, "seeds", 1)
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
        n_fits = as_int_array(d["n_fits"], "n_fits", 1)
        seeds = as_int_array(d["seeds"], "seeds", 1)
        if n_fits.shape != (self.n_lanes,) or seeds.shape != (self.n_lanes,):
            raise ValueError(f"n_fits and seeds must have shape ({self.n_lanes},)")
        self.params, self.n_fits, self.seeds = params.copy(), n_fits.copy(), seeds.copy()

    # ------------------------------------------------------------------ validation
    def check_lanes(self, lanes) -> np.ndarray:
        """``lanes`` as int64 indices of this object's lanes (else ``ValueError``)."""
        lanes = as_int_array(lanes, "lanes", 1)
        if lanes.size and (lanes.min() < 0 or lanes.max() >= self.n_lanes):
            raise ValueError(f"lane index out of range [0, {self.n_lanes}): {lanes.tolist()}")
        return lanes

    def check_samples(self, arr, name: str, n_batch: int) -> np.ndarray:
        """``arr`` as finite float64 samples ``(n_batch, N, n_dims)`` (else ``ValueError``)."""
        a = np.asarray(arr)
        if a.ndim != 3 or a.shape[0] != n_batch or a.shape[2] != self.n_dims:
            raise ValueError(f"{name} must have shape ({n_batch}, N, {self.n_dims}), got {a.shape}")
        if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
            raise ValueError(f"{name} must be a float or int array, got dtype {a.dtype}")
        a = a.astype(np.float64)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite")
        return a

    # ------------------------------------------------------------------ inference
    def module(self, lane: int):
        """Lane ``lane``'s networks (one per dimension) as a torch module, float32
        (:class:`~ffrepro.agents.dynamics_net.DynamicsNets`, imports torch)."""
        from ffrepro.agents.dynamics_net import DynamicsNets

        return DynamicsNets(self.params[self.check_lanes([lane])[0]])

    def predict(self, lanes: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Predicted displacements, float (B, M, n_dims), for inputs (B, M, n_dims)."""
        lanes = self.check_lanes(lanes)
        x = self.check_samples(inputs, "inputs", lanes.size)
        h = self.hidden
        w = self.params[lanes][:, None].astype(np.float64)  # (B, 1, D, n_par)
        z = x[..., None] * w[..., :h] + w[..., h : 2 * h]
        return (np.maximum(z, 0.0) * w[..., 2 * h : 3 * h]).sum(-1) + w[..., 3 * h]

    def displacement_table(self, lanes: np.ndarray | None = None) -> np.ndarray:
        """int64 (B, n_dims, 3): round(f_j(u)) for u = -1, 0, 1 at index u + 1."""
        lanes = np.arange(self.n_lanes) if lanes is None else self.check_lanes(lanes)
        u = np.broadcast_to(np.array([-1.0, 0.0, 1.0])[None, :, None], (lanes.size, 3, self.n_dims))
        return np.rint(self.predict(lanes, u)).astype(np.int64).transpose(0, 2, 1).copy()
