"""The dynamics models' networks (paper §3.4, Table 3): a lane's weights as the torch module."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ffrepro.agents.dynamics_model import DynamicsModels
from ffrepro.agents.dynamics_net import DynamicsNets


def test_module_is_the_models_function():
    """``DynamicsModels.module``: the lane's networks, y = w2 . relu(x w1 + b1) + b2."""
    models = DynamicsModels(2, [3, 4], hidden=2)
    models.params[1] = [[1.0, -1.0, 0.5, 0.0, 2.0, 3.0, -0.25], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.5]]
    net = models.module(1)
    # dim 0, x = 1: relu(1.5) * 2 + relu(-1) * 3 - 0.25 = 2.75; x = -1: relu(-0.5) * 2 + relu(1) * 3
    # - 0.25 = 2.75; dim 1: the bias 1.5
    out = net(torch.tensor([[1.0, 1.0], [-1.0, 7.0]])).detach().numpy()
    np.testing.assert_allclose(out, [[2.75, 1.5], [2.75, 1.5]])
    np.testing.assert_array_equal(net.stack(), models.params[1])
    np.testing.assert_allclose(models.predict(np.array([1]), np.array([[[1, 1], [-1, 7]]])), [out])
    with pytest.raises(ValueError, match="stack must have shape"):
        DynamicsNets(np.zeros((2, 6)))
