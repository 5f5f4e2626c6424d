"""MixtureDensityNetwork: metres in and out, persistence, and clear errors on bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tdcr_mdn.models import GaussianMixture, MixtureDensityNetwork
from tdcr_mdn.robot.config import robot_config
from tests.helpers.configs import compose_config
from tests.helpers.robot_configs import robot_cfg

NORM = {
    "input_mean": [0.002] * 4,
    "input_scale": [0.001] * 4,
    "output_mean": [0.0, 0.0, 0.1],
    "output_scale": [0.005, 0.005, 0.05],
}
ROBOT = {
    "name": "toy_arc",
    "n_tendons": 4,
    "length": 0.2,
    "disks": {"count": 9, "radius": 0.01},
    "tendons": [{"offset": 0.008, "angle_deg": 0.0}, {"offset": 0.008, "angle_deg": 90.0}],
}


def make_network(k: int = 3, **kwargs) -> MixtureDensityNetwork:
    torch.manual_seed(0)
    return MixtureDensityNetwork(4, k, width=16, depth=2, robot_config=ROBOT, **NORM, **kwargs)


def test_predict_is_the_normalised_mixture_mapped_to_metres() -> None:
    net = make_network()
    d = torch.rand(5, 4) * 0.005
    gmm = net.predict(d)
    assert isinstance(gmm, GaussianMixture)
    assert gmm.batch_size == 5 and gmm.n_components == 3
    x = torch.tensor(NORM["output_mean"]) + torch.randn(5, 7, 3) * torch.tensor(
        NORM["output_scale"]
    )
    # change of variables: log p_m(x) = log p_n((x - c) / s) - sum(log s)
    expected = net.normalised_mixture(d).log_prob(net.normalise_points(x)) - net.log_scale()
    torch.testing.assert_close(gmm.log_prob(x), expected.detach(), rtol=1e-5, atol=1e-4)
    # means in metres sit near the output normalisation centre
    assert float((gmm.means[..., 2] - 0.1).abs().max()) < 0.5
    one = net.predict(np.zeros(4, dtype=np.float64))
    assert one.batch_size == 1 and one.dtype == torch.float32


def test_save_load_round_trip_and_config(tmp_path: Path) -> None:
    net = make_network(k=4, activation="tanh")
    path = net.save(tmp_path / "mdn.pt")
    back = MixtureDensityNetwork.load(path, n_components=4, n_tendons=4, robot_config=ROBOT)
    assert back.config == net.config
    d = torch.rand(3, 4) * 0.005
    torch.testing.assert_close(back.predict(d).means, net.predict(d).means)


def test_load_lightning_checkpoint(tmp_path: Path) -> None:
    import lightning.pytorch as pl
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    # built like tdcr_mdn.train does: Hydra turns dict arguments into DictConfigs
    cfg = OmegaConf.create(
        {
            "_target_": "tdcr_mdn.models.module.MDNModule",
            "n_components": 2,
            "width": 8,
            "depth": 1,
            "optimizer": {"_target_": "torch.optim.Adam", "_partial_": True, "lr": 1e-3},
        }
    )
    module = instantiate(cfg, normalisation=NORM, robot_config=OmegaConf.create(ROBOT))
    trainer = pl.Trainer(
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        max_epochs=0,
    )
    trainer.strategy.connect(module)
    path = tmp_path / "m.ckpt"
    trainer.save_checkpoint(path)
    torch.load(path, weights_only=True)  # plain data only
    net = MixtureDensityNetwork.load(path)
    assert net.n_components == 2 and net.robot_config == ROBOT
    d = torch.rand(2, 4) * 0.005
    torch.testing.assert_close(net.predict(d).means, module.network.predict(d).means)


def test_load_refuses_other_k_robot_or_tendons(tmp_path: Path) -> None:
    path = make_network(k=3).save(tmp_path / "mdn.pt")
    with pytest.raises(ValueError, match=r"n_components=3, expected 5"):
        MixtureDensityNetwork.load(path, n_components=5)
    with pytest.raises(ValueError, match=r"another robot .*length"):
        MixtureDensityNetwork.load(path, robot_config={**ROBOT, "length": 0.3})
    with pytest.raises(ValueError, match=r"n_tendons=4, expected 6"):
        MixtureDensityNetwork.load(path, n_tendons=6)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        MixtureDensityNetwork.load(tmp_path / "missing.pt")
    torch.save({"something": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="neither a tdcr-mdn network file"):
        MixtureDensityNetwork.load(tmp_path / "other.pt")


def test_predict_rejects_nan_and_wrong_shape() -> None:
    net = make_network()
    d = torch.zeros(3, 4)
    d[1, 2] = float("nan")
    with pytest.raises(ValueError, match="row 1 is not finite"):
        net.predict(d)
    with pytest.raises(ValueError, match=r"expected shape \[B, T=4\]"):
        net.predict(torch.zeros(3, 5))
    with pytest.raises(ValueError, match=r"expected shape \[B, T=4\]"):
        net.predict(np.zeros((2, 3, 4)))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_components": 0}, "n_components=0"),
        ({"depth": 0}, "depth=0"),
        ({"activation": "swish"}, "activation='swish'"),
        ({"output_scale": [1.0, 0.0, 1.0]}, "output_scale: must be positive"),
        ({"input_mean": [0.0] * 3}, "input_mean: expected 4 values"),
    ],
)
def test_bad_architecture_raises(kwargs: dict, match: str) -> None:
    args = {"n_tendons": 4, "n_components": 2, **kwargs}
    with pytest.raises(ValueError, match=match):
        MixtureDensityNetwork(**args)


def test_flops_count_matches_layers() -> None:
    net = MixtureDensityNetwork(4, 5, width=32, depth=3)
    assert net.flops_per_config() == 2 * (4 * 32 + 32 * 32 * 2 + 32 * 50)


def test_the_robot_check_compares_the_physical_robot() -> None:
    """The YAML form, the composed form (schema defaults filled in) and the SI form of one
    robot are the same robot; a changed length is another."""
    yaml_form = robot_cfg()  # angle_deg / turns, as conf/robot/tdcr_4tendon.yaml spells it
    composed = compose_config("demo").robot
    si_form = robot_config(yaml_form).to_dict()
    net = MixtureDensityNetwork(n_tendons=4, n_components=2, robot_config=composed)
    for spelling in (yaml_form, si_form):
        net.check_compatible(robot_config=spelling)
    with pytest.raises(ValueError, match=r"another robot \(robot_config \[.*'length'"):
        net.check_compatible(robot_config={**yaml_form, "length": 0.25})
    toy = MixtureDensityNetwork(n_tendons=4, n_components=2, robot_config={"name": "toy_arc"})
    with pytest.raises(ValueError, match="another robot"):
        toy.check_compatible(robot_config=yaml_form)
