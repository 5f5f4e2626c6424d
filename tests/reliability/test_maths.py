"""Issue 11, the mixture maths, the point bound and the model's input space: bad input is
refused with a message naming the field, the value and what is allowed; valid input still
gives the independent reference value."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import trimesh
from scipy.special import ndtr
from torch.distributions import Categorical, MixtureSameFamily, MultivariateNormal

from tdcr_mdn.models import GaussianMixture, MixtureDensityNetwork
from tdcr_mdn.models.fast import FusedMDN, FusedTorchMDN
from tdcr_mdn.planning import Environment
from tdcr_mdn.planning.bound import (
    component_bounds,
    importance_point_probability,
    monte_carlo_point_hits,
    monte_carlo_point_probability,
    point_bound,
)
from tdcr_mdn.planning.objectives import PointBoundObjective, checked_path
from tdcr_mdn.planning.validation import ValidationSettings, monte_carlo_check
from tdcr_mdn.training.fit import build_module
from tests.helpers.configs import compose_config
from tests.helpers.robot_configs import robot_cfg


# ---------------------------------------------------------------------- 1. mixtures
def _reference_log_prob(w, mu, u, x) -> torch.Tensor:
    """torch.distributions' log density of the mixture (precision U^T U) at ``x [B, N, 3]``."""
    precision = u.transpose(-1, -2) @ u
    mix = MixtureSameFamily(
        Categorical(probs=w), MultivariateNormal(mu, precision_matrix=precision)
    )
    return mix.log_prob(x.transpose(0, 1)).transpose(0, 1)


def _parameters(dtype: torch.dtype):
    gen = torch.Generator().manual_seed(3)
    mu = torch.randn(2, 3, 3, generator=gen, dtype=torch.float64) * 0.01
    u = torch.triu(torch.randn(2, 3, 3, 3, generator=gen, dtype=torch.float64)) * 5
    u = u + torch.diag_embed(torch.rand(2, 3, 3, generator=gen, dtype=torch.float64) * 50 + 20)
    w = torch.softmax(torch.randn(2, 3, generator=gen, dtype=torch.float64), -1)
    x = mu[:, :1] + torch.randn(2, 5, 3, generator=gen, dtype=torch.float64) * 0.02
    return (t.to(dtype) for t in (w, mu, u, x))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_unnormalised_log_weights_are_refused(dtype: torch.dtype) -> None:
    w, mu, u, x = _parameters(dtype)
    with pytest.raises(ValueError, match=r"log_weights: .*sum to 1 .*row 0 sums to 2\b"):
        GaussianMixture(log_weights=torch.log(2 * w), means=mu, precision_factors=u)
    # float rounding of log_softmax is within the tolerance; the density is the reference
    gmm = GaussianMixture(log_weights=torch.log_softmax(torch.log(w), -1), means=mu,
                          precision_factors=u)  # fmt: skip
    ref = _reference_log_prob(w.double(), mu.double(), u.double(), x.double())
    tol = 1e-3 if dtype == torch.float32 else 1e-9
    torch.testing.assert_close(gmm.log_prob(x).double(), ref, rtol=tol, atol=tol)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_a_log_diagonal_that_contradicts_u_is_refused(dtype: torch.dtype) -> None:
    w, mu, u, x = _parameters(dtype)
    wrong = torch.zeros(2, 3, 3, dtype=dtype)
    with pytest.raises(ValueError, match=r"precision_log_diagonal: .*largest disagreement"):
        GaussianMixture(weights=w, means=mu, precision_factors=u, precision_log_diagonal=wrong)
    right = torch.log(torch.diagonal(u, dim1=-2, dim2=-1))
    gmm = GaussianMixture(weights=w, means=mu, precision_factors=u, precision_log_diagonal=right)
    ref = _reference_log_prob(w.double(), mu.double(), u.double(), x.double())
    tol = 1e-3 if dtype == torch.float32 else 1e-9
    torch.testing.assert_close(gmm.log_prob(x).double(), ref, rtol=tol, atol=tol)


# ---------------------------------------------------------------------- 2. the point bound
def _plane_env(offset: float) -> Environment:
    h = 20.0
    verts = [[offset, -h, -h], [offset, h, -h], [offset, h, h], [offset, -h, h]]
    return Environment(trimesh.Trimesh(verts, [[0, 1, 2], [0, 2, 3]], process=False),
                       free_space="soup")  # fmt: skip


SD = 0.01
U_GOOD = np.eye(3) / SD  # isotropic, 1 cm


def _arrays(weights, factor=U_GOOD):
    w = np.asarray([weights], dtype=np.float64)
    k = w.shape[1]
    return SimpleNamespace(
        weights=w,
        means=np.zeros((1, k, 3)),
        precision_factors=np.broadcast_to(factor, (1, k, 3, 3)).copy(),
    )


BOUND_FUNCTIONS = {
    "point_bound": lambda g, e: point_bound(g, e),
    "component_bounds": lambda g, e: component_bounds(g, e),
    "monte_carlo_point_hits": lambda g, e: monte_carlo_point_hits(g, e, 10),
    "monte_carlo_point_probability": lambda g, e: monte_carlo_point_probability(g, e, 10),
    "importance_point_probability": lambda g, e: importance_point_probability(g, e, 10),
    "monte_carlo_check": lambda g, e: monte_carlo_check(
        g, e, ValidationSettings(mc_samples=10, importance_samples=10)
    ),
}
LOWER = np.array([[1 / SD, 0, 0], [0.3 / SD, 1 / SD, 0], [0, 0, 1 / SD]])


@pytest.mark.parametrize("name", sorted(BOUND_FUNCTIONS))
@pytest.mark.parametrize(
    ("gmm", "match"),
    [
        (_arrays([0.1, 0.1]), r"gmm\.weights: every row must sum to 1 .*row 0 sums to 0\.2"),
        (_arrays([1.5, -0.5]), r"gmm\.weights: must be non-negative, weights\[0, 1\]=-0\.5"),
        (_arrays([0.5, 0.5], LOWER), r"gmm\.precision_factors: must be upper triangular.*30"),
        (_arrays([0.5, 0.5], -U_GOOD), r"gmm\.precision_factors: diagonal must be positive"),
        (SimpleNamespace(weights=np.ones((1, 1)), means=np.full((1, 1, 3), np.nan),
                         precision_factors=U_GOOD[None, None]), r"gmm\.means: contains NaN"),
        (SimpleNamespace(weights=np.ones((1, 1)), means=np.zeros((1, 2, 3)),
                         precision_factors=U_GOOD[None, None]), r"gmm: expected weights \[B, K"),
    ],
)  # fmt: skip
def test_the_point_bound_checks_the_mixture_it_bounds(name: str, gmm, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        BOUND_FUNCTIONS[name](gmm, _plane_env(0.02))


@pytest.mark.parametrize("name", sorted(BOUND_FUNCTIONS))
def test_float32_weights_carried_in_float64_pass(name: str) -> None:
    # the planner's Monte Carlo check hands the network's float32 softmax on as float64:
    # rows then sum to 1 only within float32 rounding (a 1e-8 tolerance refused them)
    logits = torch.randn(64, 10, generator=torch.Generator().manual_seed(3))
    w = torch.softmax(logits, -1).double().numpy()
    assert np.abs(w.sum(1) - 1).max() > 1e-8
    gmm = SimpleNamespace(
        weights=w, means=np.zeros((64, 10, 3)),
        precision_factors=np.broadcast_to(U_GOOD, (64, 10, 3, 3)).copy(),
    )  # fmt: skip
    assert BOUND_FUNCTIONS[name](gmm, _plane_env(0.02)) is not None  # no ValueError


@pytest.mark.parametrize("name", sorted(BOUND_FUNCTIONS))
def test_the_point_bound_checks_its_environment(name: str) -> None:
    with pytest.raises(TypeError, match=r"env: expected a tdcr_mdn\.planning\.Environment"):
        BOUND_FUNCTIONS[name](_arrays([1.0]), SimpleNamespace(triangles=np.zeros((1, 3, 3))))


def test_a_valid_mixture_gets_the_closed_form_bound() -> None:
    """Two components at the origin, a plane 2 sd away: the bound is 1 - Phi(2)."""
    env = _plane_env(2 * SD)
    bound = point_bound(_arrays([0.25, 0.75]), env)
    np.testing.assert_allclose(bound, [1 - ndtr(2.0)], rtol=0, atol=1e-9)
    # the same from a float32 GaussianMixture (weights rounded by float32)
    factors = torch.from_numpy(U_GOOD).float().expand(1, 2, 3, 3)
    gmm = GaussianMixture(
        weights=torch.tensor([[0.3, 0.7]]), means=torch.zeros(1, 2, 3), precision_factors=factors
    )
    np.testing.assert_allclose(point_bound(gmm, env), [1 - ndtr(2.0)], rtol=1e-5)


# ---------------------------------------------------------------------- 3. units
@pytest.fixture(scope="module")
def robot_network() -> MixtureDensityNetwork:
    torch.manual_seed(0)
    return MixtureDensityNetwork(
        4, 2, width=8, depth=1, robot_config=robot_cfg(),
        input_mean=[0.01] * 4, input_scale=[0.01] * 4,
        output_mean=[0.0, 0.0, 0.1], output_scale=[0.02, 0.02, 0.05],
    )  # fmt: skip


MM_MESSAGE = (
    r"tendon_displacements\[0, 0\]: 10\.0 m is outside tendon 0's limits \[-0\.01, 0\.04\] m: "
    r"values in mm\? divide by 1000"
)


def test_predict_refuses_millimetres_and_names_the_limits(robot_network) -> None:
    net = robot_network
    lo, hi = net.displacement_limits
    assert lo.tolist() == [-0.01] * 4 and hi.tolist() == [0.04] * 4
    with pytest.raises(ValueError, match=MM_MESSAGE):
        net.predict([[10.0, 0, 0, 0]])
    with pytest.raises(ValueError, match=MM_MESSAGE):
        net.mixture(torch.tensor([[10.0, 0, 0, 0]]))
    with pytest.raises(ValueError, match=r"\[0, 2\]: 100\.0 m is outside .*displacement box"):
        net.predict([[0.0, 0.0, 100.0, 0.0]])
    with pytest.raises(ValueError, match="row 0 is not finite"):
        net.predict([[math.inf, 0, 0, 0]])
    # the limits themselves, a hair past them, and float32-rounded limits are inside
    edge = torch.tensor([[-0.01 - 5e-10, 0.04 + 5e-10, 0.04, -0.01]], dtype=torch.float64)
    assert net.predict(edge).batch_size == 1
    assert net.predict(edge.float()).batch_size == 1


def test_the_actuation_model_refuses_commands_outside_the_robot_limits() -> None:
    from tests.helpers.risk import gaussian_actuation

    model = gaussian_actuation(1e-3, robot_config=robot_cfg())
    assert model.parameters_in_metres(np.zeros((2, 4)))[0].shape == (2, 1)
    with pytest.raises(ValueError, match=r"commanded\[1, 3\]: 25\.0 m is outside tendon 3's"):
        model.parameters_in_metres(np.array([[0.0] * 4, [0.0, 0.0, 0.0, 25.0]]))
    with pytest.raises(ValueError, match=r"commanded: row 0 is not finite"):
        model.sample_each(np.full((1, 4), np.nan), np.zeros(1), np.zeros((1, 4)))


@pytest.mark.parametrize("fused_class", [FusedMDN, FusedTorchMDN])
@pytest.mark.parametrize("batch", [1, 3])
def test_the_fused_paths_check_the_input_space(robot_network, fused_class, batch: int) -> None:
    fused = fused_class(robot_network)
    d = np.zeros((batch, 4), dtype=np.float32)
    d[0, 0] = 10.0
    call = fused if fused_class is FusedMDN else (lambda x: fused(torch.from_numpy(x)))
    with pytest.raises(ValueError, match=MM_MESSAGE):
        call(d)
    d[0, 0] = np.nan
    with pytest.raises(ValueError, match="row 0 is not finite"):
        call(d)
    if fused_class is FusedMDN:
        with pytest.raises(ValueError, match=MM_MESSAGE):
            fused.mixture(np.array([[10.0, 0, 0, 0]]))
    good = np.full((batch, 4), 0.04, dtype=np.float32)
    ref = robot_network.predict(torch.from_numpy(good)).means.numpy()
    np.testing.assert_allclose(np.asarray(call(good)[1]), ref, rtol=1e-4, atol=1e-6)


def test_the_planning_objectives_check_the_waypoints() -> None:
    limits = (np.full(4, -0.01), np.full(4, 0.04))
    with pytest.raises(ValueError, match=r"path\[1, 3\]: 20\.0 m is outside tendon 3's .*mm\?"):
        checked_path([[0, 0, 0, 0], [0, 0, 0, 20.0]], 4, limits)
    with pytest.raises(ValueError, match=r"path: expected shape \[N >= 1, T=4\]"):
        checked_path(np.zeros((2, 3)), 4, limits)
    objective = PointBoundObjective(lambda d: np.full(len(d), 2.0))
    with pytest.raises(ValueError, match=r"bound_fn: expected 2 point bounds in \[0, 1\]"):
        objective.evaluate(np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"path: row 0 is not finite"):
        PointBoundObjective(lambda d: np.zeros(len(d))).evaluate(np.full((2, 4), np.nan))


# ---------------------------------------------------------------------- 4. constructor
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_components": "abc"}, r"n_components='abc': expected an integer >= 1"),
        ({"width": 12.5}, r"width=12\.5: expected an integer >= 1"),
        ({"depth": True}, r"depth=True: expected an integer >= 1"),
        ({"activation": ["relu"]}, r"activation=\['relu'\]: allowed are \["),
        ({"data_format_version": "abc"}, r"data_format_version='abc': expected an integer"),
        ({"input_mean": "abc"}, r"input_mean='abc': expected 4 numbers"),
        ({"robot_config": "abc"}, r"robot_config='abc': expected a mapping"),
        ({"robot_config": robot_cfg(), "n_tendons": 3}, r"robot has 4 tendons but n_tendons=3"),
    ],
)
def test_every_constructor_argument_is_checked(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        MixtureDensityNetwork(**{"n_tendons": 4, "n_components": 2, **kwargs})


def test_model_n_components_abc_is_named_where_the_model_is_built() -> None:
    """``tdcr-train model.n_components=abc``: the module the ``model`` group instantiates."""
    cfg = compose_config("train", "model.n_components=abc")
    dm = SimpleNamespace(n_tendons=4, normalisation=None, robot_config=None, format_version=1)
    with pytest.raises(Exception, match=r"n_components='abc': expected an integer >= 1"):
        build_module(cfg, dm)


# ---------------------------------------------------------------------- 5. checkpoints
def _saved(tmp_path: Path) -> Path:
    return MixtureDensityNetwork(4, 2, width=4, depth=1).save(tmp_path / "mdn.pt")


def _damaged(tmp_path: Path, how: str) -> Path:
    path = _saved(tmp_path)
    data = path.read_bytes()
    if how == "text":
        path.write_text("version https://git-lfs.github.com/spec/v1\noid sha256:abc\n")
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "truncated":
        path.write_bytes(data[: len(data) // 2])
    else:  # one bit flipped in the middle of the weights
        with zipfile.ZipFile(path) as archive:
            info = max(archive.infolist(), key=lambda i: i.file_size)
        local = info.header_offset  # the local header's name and extra lengths
        name_len, extra_len = (int.from_bytes(data[local + i : local + i + 2], "little")
                               for i in (26, 28))  # fmt: skip
        at = local + 30 + name_len + extra_len + info.file_size // 2
        path.write_bytes(data[:at] + bytes([data[at] ^ 0x10]) + data[at + 1 :])
    return path


@pytest.mark.parametrize("how", ["text", "empty", "truncated", "bitflip"])
def test_a_damaged_checkpoint_is_named_with_cause_and_fix(tmp_path: Path, how: str) -> None:
    path = _damaged(tmp_path, how)
    with pytest.raises(ValueError, match=rf"{path}: .*retrain the model") as err:
        MixtureDensityNetwork.load(path)
    assert "weights_only=False" not in str(err.value)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda p: p.pop("config"), r"has no 'config'"),
        (lambda p: p.update(config=[1, 2]), r"config is a list, expected a mapping"),
        (lambda p: p["config"].update(colour="red"), r"config has unknown keys \['colour'\]"),
        (lambda p: p["config"].update(n_components="x"), r"config: n_components='x'"),
        (lambda p: p["state_dict"].update({"trunk.0.weight": "abc"}), r"\['trunk\.0\.weight'\]"),
        (lambda p: p["state_dict"].pop("trunk.0.weight"), r"state_dict does not fit .*trunk"),
    ],
)
def test_a_payload_with_missing_or_wrong_keys_names_the_key(tmp_path: Path, change, match) -> None:
    payload = torch.load(_saved(tmp_path), weights_only=True)
    change(payload)
    torch.save(payload, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match=match):
        MixtureDensityNetwork.load(tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="holds a list"):
        MixtureDensityNetwork.from_checkpoint_dict([1, 2], source="x.pt")  # type: ignore[arg-type]
    back = MixtureDensityNetwork.load(_saved(tmp_path))
    assert back.n_components == 2
