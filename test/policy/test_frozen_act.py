"""FlowMatchingPolicy.frozen_act, the deployed backend's sampler: the same chunks as `act` from the same noise (up
to float32 rounding), for both predictions and any batch, and stale once the weights change (by contract)."""

import pytest
import torch

from fan_ros.policy.models import FlowMatchingPolicy


@pytest.mark.parametrize("prediction", ["sample", "velocity"])
@pytest.mark.parametrize("batch", [1, 5])
def test_frozen_act_gives_acts_chunks_from_the_same_noise(prediction, batch):
    torch.manual_seed(0)
    model = FlowMatchingPolicy(20, 14, chunk=4, hidden=32, layers=2, integration_steps=7, prediction=prediction).eval()
    with torch.no_grad():  # weights away from their initialization, so every layer matters
        for parameter in model.parameters():
            parameter.add_(0.3 * torch.randn_like(parameter))
    obs = torch.randn(batch, 20)
    expected = model.act(obs, torch.Generator().manual_seed(11))
    got = model.frozen_act()(obs, torch.Generator().manual_seed(11))
    assert got.shape == expected.shape == (batch, 4, 14)
    assert torch.allclose(got, expected, atol=1e-5, rtol=1e-5)
    assert not torch.allclose(got, model.frozen_act()(obs, torch.Generator().manual_seed(12)), atol=1e-3)


def test_frozen_act_keeps_the_time_conditioning_it_was_built_with():
    torch.manual_seed(1)
    model = FlowMatchingPolicy(6, 2, chunk=2, hidden=16, layers=1, integration_steps=3).eval()
    frozen = model.frozen_act()
    obs = torch.randn(1, 6)
    before = frozen(obs, torch.Generator().manual_seed(0))
    with torch.no_grad():
        model.blocks[0].film.bias.add_(1.0)  # the FiLM of every step changes
    assert torch.allclose(frozen(obs, torch.Generator().manual_seed(0)), before)
    assert torch.allclose(model.frozen_act()(obs, torch.Generator().manual_seed(0)),
                          model.act(obs, torch.Generator().manual_seed(0)), atol=1e-5)
    assert not torch.allclose(model.act(obs, torch.Generator().manual_seed(0)), before, atol=1e-4)
