"""The dynamics networks as a PyTorch module (paper §3.4, Table 3; method §3).

:class:`DynamicsNets` is the definition the compiled training loop
(:func:`ffrepro.kernels.model.train`) implements: ``K`` independent one-input networks
1-H-1, ``f_k(x) = w2_k . relu(x w1_k + b1_k) + b2_k``, trained on the sum of their own mean
squared errors. Its weights use the layout of :class:`ffrepro.agents.dynamics_model.DynamicsModels`
(one row per network: ``w1[0:H], b1[H:2H], w2[2H:3H], b2[3H]``), so ``torch.autograd`` and
``torch.optim.Adam`` can check the loop step by step (tests/kernels/test_model.py and
tests/drivers/test_model_training.py).
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["DynamicsNets"]


class DynamicsNets(torch.nn.Module):
    """``K`` networks 1-H-1 (ReLU hidden layer, linear output) from a ``(K, 3H+1)`` stack."""

    def __init__(self, stack: np.ndarray | torch.Tensor, dtype: torch.dtype = torch.float32):
        super().__init__()
        rows = torch.as_tensor(np.asarray(stack), dtype=dtype)
        if rows.ndim != 2 or (rows.shape[1] - 1) % 3 or rows.shape[1] < 4:
            raise ValueError(f"stack must have shape (K, 3H+1), got {tuple(rows.shape)}")
        h = (rows.shape[1] - 1) // 3
        self.w1 = torch.nn.Parameter(rows[:, :h].clone())
        self.b1 = torch.nn.Parameter(rows[:, h : 2 * h].clone())
        self.w2 = torch.nn.Parameter(rows[:, 2 * h : 3 * h].clone())
        self.b2 = torch.nn.Parameter(rows[:, 3 * h].clone())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` (..., K): one input per network; returns (..., K)."""
        hidden = torch.relu(x[..., None] * self.w1 + self.b1)
        return (hidden * self.w2).sum(-1) + self.b2

    def loss(self, x: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Sum over networks of each one's MSE on its valid samples; all (n, K), ``valid`` bool."""
        sq = torch.where(valid, (self(x) - target) ** 2, 0.0)
        return (sq.sum(0) / valid.sum(0)).sum()

    def stack(self) -> np.ndarray:
        """The weights as a ``(K, 3H+1)`` array (the layout of the constructor)."""
        with torch.no_grad():
            parts = [self.w1, self.b1, self.w2, self.b2[:, None]]
            return torch.cat(parts, dim=1).numpy().copy()
