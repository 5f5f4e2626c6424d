"""``predict`` has one public path: small CPU batches run through the fused numpy forward
of the current weights, which must equal the Lightning module's own computation."""

from __future__ import annotations

import functools
import re

import numpy as np
import pytest
import torch

from tdcr_mdn.models import MixtureDensityNetwork
from tdcr_mdn.models.fast import FusedMDN
from tdcr_mdn.models.module import MDNModule
from tdcr_mdn.models.network import FUSED_MAX_BATCH

NORMALISATION = ("input_mean", "input_scale", "output_mean", "output_scale")


def _relative(a: torch.Tensor, b: torch.Tensor) -> float:
    """Largest ``|a - b| / max(|b|, 1)`` (log-densities near 0 compared absolutely)."""
    return ((a.double() - b.double()).abs() / b.double().abs().clamp_min(1.0)).max().item()


def _network(activation: str = "silu", k: int = 4, seed: int = 0) -> MixtureDensityNetwork:
    torch.manual_seed(seed)
    net = MixtureDensityNetwork(
        4, k, width=32, depth=3, activation=activation,
        input_mean=[0.015] * 4, input_scale=[0.012] * 4,
        output_mean=[0.01, -0.02, 0.1], output_scale=[0.004, 0.006, 0.05],
        robot_config={"displacement_limits": [-0.01, 0.04]},
    )  # fmt: skip
    with torch.no_grad():  # spread the components, as a trained network has them
        for p in net.parameters():
            p.mul_(3.0)
    return net.eval()


def _module_log_prob(module: MDNModule, d: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Per-point log-density in metres exactly as MDNModule's NLL computes it."""
    net = module.network
    with torch.no_grad():
        gmm = net.normalised_mixture(d)
        return gmm.log_prob(net.normalise_points(x)) - net.log_scale()


def _as_float64(module: MDNModule) -> MDNModule:
    double = MDNModule(
        module.network.n_components, functools.partial(torch.optim.Adam, lr=1e-3),
        width=module.network.width, depth=module.network.depth,
        activation=module.network.activation,
        normalisation={k: getattr(module.network, k).tolist() for k in NORMALISATION},
    )  # fmt: skip
    double.network.load_state_dict(module.network.state_dict())
    return double.double().eval()


def _points(net: MixtureDensityNetwork, d: torch.Tensor, n: int) -> torch.Tensor:
    with torch.no_grad():
        gmm = net.mixture(d)
    return gmm.sample(n, generator=torch.Generator().manual_seed(1))  # [B, n, 3]


@pytest.mark.parametrize("activation", ["silu", "tanh", "relu", "gelu"])
@pytest.mark.parametrize("batch", [1, 7, FUSED_MAX_BATCH])
def test_predict_equals_the_lightning_module(activation: str, batch: int, monkeypatch) -> None:
    trained = _network(activation)
    module = MDNModule(
        trained.n_components,
        functools.partial(torch.optim.Adam, lr=1e-3),
        width=trained.width, depth=trained.depth, activation=activation,
        normalisation={k: getattr(trained, k).tolist() for k in NORMALISATION},
        robot_config=trained.robot_config,
    )  # fmt: skip
    module.network.load_state_dict(trained.state_dict())
    module.eval()
    net = module.network
    rng = np.random.default_rng(batch)
    d = torch.from_numpy(rng.uniform(-0.01, 0.04, size=(batch, 4)).astype(np.float32))
    x = _points(net, d, 50)
    calls = []
    mixture = FusedMDN.mixture
    monkeypatch.setattr(FusedMDN, "mixture", lambda self, x: calls.append(1) or mixture(self, x))
    gmm = net.predict(d)
    assert calls == [1], "a small CPU batch must take the fused path"
    assert gmm.log_weights.dtype == torch.float32
    want = _module_log_prob(module, d, x)
    got = gmm.log_prob(x)
    # float32 is the floor: the module's own log-densities differ from the float64 ones
    # by up to ~7e-6 relative here, so the fused path must be as close to float64 as the
    # module is (and within 2e-5 of the module), not bit-equal to it
    exact = _module_log_prob(_as_float64(module), d.double(), x.double())
    floor = _relative(want, exact)
    assert _relative(got, exact) <= 2 * floor + 1e-6, (_relative(got, exact), floor)
    assert _relative(got, want) <= 2e-5
    torch.testing.assert_close(gmm.weights.sum(-1), torch.ones(batch), rtol=0, atol=1e-6)
    # the same mixture as the torch path, parameter by parameter
    with torch.no_grad():
        ref = net.mixture(d)
    torch.testing.assert_close(gmm.means, ref.means, rtol=1e-5, atol=1e-6)  # 1 um
    torch.testing.assert_close(gmm.precision_factors, ref.precision_factors, rtol=1e-5, atol=1e-3)
    torch.testing.assert_close(gmm.log_weights, ref.log_weights, rtol=1e-5, atol=1e-6)


def test_predict_takes_numpy_lists_and_one_row_alike() -> None:
    net = _network()
    d = [0.01, 0.0, 0.02, 0.03]
    a, b = net.predict(d), net.predict(np.array([d]))
    c = net.predict(torch.tensor([d], dtype=torch.float64))
    for other in (b, c):
        torch.testing.assert_close(a.means, other.means)
        torch.testing.assert_close(a.log_weights, other.log_weights)
    big = np.tile(np.array([d]), (FUSED_MAX_BATCH + 1, 1))  # the torch path
    torch.testing.assert_close(net.predict(big).means[:1], a.means, rtol=1e-5, atol=1e-8)


def test_predict_results_own_their_memory() -> None:
    net = _network()
    first = net.predict([[0.0, 0.0, 0.0, 0.0]])
    kept = first.means.clone()
    net.predict([[0.04, 0.04, -0.01, 0.0]])
    torch.testing.assert_close(first.means, kept)


def _edit_in_place(net: MixtureDensityNetwork) -> None:
    with torch.no_grad():
        net.means_head.bias.add_(0.5)


def _optimizer_step(net: MixtureDensityNetwork) -> None:
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    loss = net.mixture(torch.full((3, 4), 0.01)).means.sum()
    loss.backward()
    opt.step()


def _load_other(net: MixtureDensityNetwork) -> None:
    net.load_state_dict(_network(seed=5).state_dict())


def _replace_layer(net: MixtureDensityNetwork) -> None:
    net.means_head = torch.nn.Linear(net.means_head.in_features, net.means_head.out_features)


def _rescale_output(net: MixtureDensityNetwork) -> None:
    net.output_mean.add_(0.01)


@pytest.mark.parametrize(
    "change", [_edit_in_place, _optimizer_step, _load_other, _replace_layer, _rescale_output]
)
def test_the_fused_path_follows_every_change_of_the_weights(change) -> None:
    net = _network()
    d = torch.tensor([[0.01, 0.0, 0.02, 0.03]])
    before = net.predict(d).means.clone()
    change(net)
    after = net.predict(d)
    with torch.no_grad():
        ref = net.mixture(d)
    assert not torch.allclose(after.means, before)
    torch.testing.assert_close(after.means, ref.means, rtol=1e-5, atol=1e-8)


def test_predict_keeps_the_training_mode_and_float64_networks_use_torch() -> None:
    net = _network().train()
    net.predict([[0.0] * 4])
    assert net.training
    double = _network().double()
    gmm = double.predict([[0.0] * 4])
    assert gmm.means.dtype == torch.float64
    with pytest.raises(ValueError, match="the fused forward folds a float32 network on the CPU"):
        double.fused()


@pytest.mark.parametrize("bad", [[[10.0, 0, 0, 0]], [[np.nan, 0, 0, 0]], [[0.0, 0, 0]]])
def test_the_fused_path_refuses_what_the_torch_path_refuses(bad) -> None:
    net = _network()
    messages = []
    for d in (bad, np.tile(np.asarray(bad, dtype=np.float64), (FUSED_MAX_BATCH + 1, 1))):
        with pytest.raises(ValueError) as err:
            net.predict(d)
        messages.append(re.sub(r"got \(\d+, ", "got (B, ", str(err.value)))
    assert messages[0] == messages[1], messages
