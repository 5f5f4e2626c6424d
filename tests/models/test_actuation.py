"""The offset mixture network: its density against scipy, its samples against its moments."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.stats import multivariate_normal

from tdcr_mdn.models import MixtureDensityNetwork
from tdcr_mdn.models.actuation import (
    ActuationEnsemble,
    ActuationMDN,
    advance_memory,
    motion_memory,
    offset_nll,
)
from tdcr_mdn.sim.hysteresis import HysteresisConfig, TendonHysteresis, straight_path


@pytest.fixture
def model() -> ActuationMDN:
    torch.manual_seed(0)
    net = ActuationMDN(
        n_tendons=4,
        n_components=3,
        width=16,
        depth=2,
        input_mean=[0.01] * 4,
        input_scale=[0.01] * 4,
        offset_scale=[3e-4] * 4,
    )
    with torch.no_grad():  # distinct, skewed components
        for p in net.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return net.eval()


def test_density_is_the_mixture_scipy_computes(model: ActuationMDN) -> None:
    rng = np.random.default_rng(1)
    d = rng.uniform(-0.01, 0.04, (5, 4)).astype(np.float32)
    x = rng.normal(0, 5e-4, (5, 4)).astype(np.float32)
    weights, means, tril, _ = (v.double().numpy() for v in model.parameters_in_metres(d))
    want = [
        np.log(
            sum(
                weights[b, k]
                * multivariate_normal(means[b, k], tril[b, k] @ tril[b, k].T).pdf(x[b])
                for k in range(3)
            )
        )
        for b in range(5)
    ]
    got = model.log_prob(torch.from_numpy(d), torch.from_numpy(x)).detach().double().numpy()
    np.testing.assert_allclose(got, want, rtol=1e-4)
    nll = offset_nll(model, torch.from_numpy(d), torch.from_numpy(x)).item()
    assert nll == pytest.approx(-np.mean(want) + 4 * np.log(1e3), rel=1e-4)


def test_unobserved_entries_are_integrated_out(model: ActuationMDN) -> None:
    """With ``observed``, each row's density is scipy's mixture of the marginal Gaussians
    over its observed entries (every pattern of four tendons, none to all), whatever the
    unobserved entries hold; its NLL counts the millimetres of the observed entries only."""
    patterns = np.array(list(itertools.product([False, True], repeat=4)))  # [16, 4]
    rng = np.random.default_rng(2)
    d = rng.uniform(-0.01, 0.04, (16, 4)).astype(np.float32)
    x = rng.normal(0, 5e-4, (16, 4)).astype(np.float32)
    weights, means, tril, _ = (v.double().numpy() for v in model.parameters_in_metres(d))
    want = []
    for b, o in enumerate(patterns):
        cov = tril[b] @ tril[b].transpose(0, 2, 1)
        want.append(
            np.log(
                sum(
                    weights[b, k]
                    * multivariate_normal(means[b, k][o], cov[k][np.ix_(o, o)]).pdf(x[b][o])
                    for k in range(3)
                )
            )
            if o.any()
            else 0.0
        )
    observed = torch.from_numpy(patterns)
    got = model.log_prob(torch.from_numpy(d), torch.from_numpy(x), observed=observed)
    np.testing.assert_allclose(got.detach().double().numpy(), want, rtol=1e-4, atol=1e-9)
    junk = np.where(patterns, x, 1.0).astype(np.float32)  # 1 m where not observed
    again = model.log_prob(torch.from_numpy(d), torch.from_numpy(junk), observed=observed)
    torch.testing.assert_close(again, got)
    full = model.log_prob(torch.from_numpy(d), torch.from_numpy(x))
    torch.testing.assert_close(got[-1], full[-1])  # all observed: the full density
    nll = offset_nll(model, torch.from_numpy(d), torch.from_numpy(x), observed=observed)
    counts = patterns.sum(1)
    assert nll.item() == pytest.approx(-np.mean(np.array(want) - counts * np.log(1e3)), rel=1e-4)
    nll.backward()  # differentiable through the grouping
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in model.parameters())
    with pytest.raises(ValueError, match="observed: expected shape"):
        model.log_prob(torch.from_numpy(d), torch.from_numpy(x), observed=observed[:, :3])


def test_a_measurement_noise_convolves_every_component(model: ActuationMDN) -> None:
    """With ``noise``, the density is scipy's mixture with every component's covariance
    plus the noise, also over each row's observed entries alone, and with one noise per
    row each row's own; the sampled mixture (its parameters) stays the same. A noise of the
    wrong shape is refused."""
    patterns = np.array(list(itertools.product([False, True], repeat=4)))[1:]  # [15, 4]
    rng = np.random.default_rng(4)
    d = rng.uniform(-0.01, 0.04, (15, 4)).astype(np.float32)
    x = rng.normal(0, 5e-4, (15, 4)).astype(np.float32)
    a = rng.normal(0, 1.5e-4, (4, 4))
    noise = a @ a.T + np.full((4, 4), 1e-8)  # correlated, like the fit's common mode
    before = [v.clone() for v in model.parameters_in_metres(d)]
    weights, means, tril, _ = (v.double().numpy() for v in before)
    want = []
    for b, o in enumerate(patterns):
        cov = tril[b] @ tril[b].transpose(0, 2, 1) + noise
        want.append(
            np.log(
                sum(
                    weights[b, k]
                    * multivariate_normal(means[b, k][o], cov[k][np.ix_(o, o)]).pdf(x[b][o])
                    for k in range(3)
                )
            )
        )
    observed = torch.from_numpy(patterns)
    got = model.log_prob(torch.from_numpy(d), torch.from_numpy(x), observed=observed, noise=noise)
    np.testing.assert_allclose(got.detach().double().numpy(), want, rtol=1e-4)
    full = model.log_prob(torch.from_numpy(d), torch.from_numpy(x), noise=noise)
    torch.testing.assert_close(full[-1], got[-1])
    assert (got < model.log_prob(torch.from_numpy(d), torch.from_numpy(x), observed=observed)).any()
    for old, new in zip(before, model.parameters_in_metres(d), strict=True):
        torch.testing.assert_close(old, new)
    # one noise per row: row b's density is the mixture convolved with its own
    scales = rng.uniform(0.2, 3.0, 15)
    rows = scales[:, None, None] * noise
    each = model.log_prob(torch.from_numpy(d), torch.from_numpy(x), observed=observed, noise=rows)
    for b in (0, 7, 14):
        one = model.log_prob(torch.from_numpy(d[b : b + 1]), torch.from_numpy(x[b : b + 1]),
                             observed=observed[b : b + 1], noise=rows[b])  # fmt: skip
        torch.testing.assert_close(each[b : b + 1], one)
    with pytest.raises(ValueError, match=r"noise: expected a finite \[4, 4\] or \[B=15, 4, 4\]"):
        model.log_prob(torch.from_numpy(d), torch.from_numpy(x), noise=noise[:3, :3])


def test_shared_random_numbers_sample_the_mixture(model: ActuationMDN) -> None:
    rng = np.random.default_rng(2)
    d = np.array([[0.0, 0.01, 0.02, 0.005], [0.02, 0.0, 0.0, 0.01]], dtype=np.float32)
    n = 200_000
    offsets = model.sample_offsets(d, rng.random(n), rng.standard_normal((n, 4)))
    assert offsets.shape == (n, 2, 4)
    weights, means, tril, _ = (v.double().numpy() for v in model.parameters_in_metres(d))
    for b in range(2):
        mean = (weights[b, :, None] * means[b]).sum(0)
        cov = sum(
            weights[b, k] * (tril[b, k] @ tril[b, k].T + np.outer(means[b, k], means[b, k]))
            for k in range(3)
        ) - np.outer(mean, mean)
        np.testing.assert_allclose(offsets[:, b].mean(0), mean, atol=4e-6)
        np.testing.assert_allclose(np.cov(offsets[:, b].T), cov, atol=3e-8, rtol=0.03)
    # one sample per configuration is the diagonal of all samples at all configurations
    u, z = rng.random(2), rng.standard_normal((2, 4))
    each = model.sample_each(d, u, z)
    every = model.sample_offsets(d, u, z)
    np.testing.assert_allclose(each, np.stack([every[0, 0], every[1, 1]]))
    # the same random numbers at the same configuration give the same offset
    again = model.sample_offsets(np.repeat(d[:1], 3, 0), np.full(1, 0.4), np.ones((1, 4)))
    assert np.allclose(again[0, 0], again[0, 1]) and np.allclose(again[0, 0], again[0, 2])


def test_round_trip_and_bad_input(model: ActuationMDN, tmp_path: Path) -> None:
    back = ActuationMDN.load(model.save(tmp_path / "a.pt"))
    d = np.zeros((2, 4), dtype=np.float32)
    for x, y in zip(back.parameters_in_metres(d), model.parameters_in_metres(d), strict=True):
        assert torch.equal(x, y)
    with pytest.raises(ValueError, match=r"commanded: expected finite displacements \[B, T=4\]"):
        model.parameters_in_metres(np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"actuation\.n_components=0"):
        ActuationMDN(n_tendons=4, n_components=0)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        ActuationMDN.load(tmp_path / "absent.pt")


def test_motion_memory_is_the_play_operator_of_the_simulated_tendons() -> None:
    """Against tdcr_mdn.sim.hysteresis (one play band, centred start, no direct share): the
    effective offset is -width * memory along any commanded path."""
    width = 4e-4
    config = HysteresisConfig(
        name="one band",
        play_half_widths=(width,),
        play_weights=(1.0,),
        direct_weight=0.0,
        initial_state="centred",
    )
    rng = np.random.default_rng(4)
    path = np.cumsum(rng.normal(0, 3e-4, (60, 2, 4)), axis=0)  # [steps, B=2, T=4] m
    play = TendonHysteresis(config, 4)
    play.reset(path[0])
    memory = np.zeros((2, 4))
    for before, after in itertools.pairwise(path):
        play.drive(straight_path(before, after, 1e-5))
        memory = advance_memory(memory, before, after, width)
        offset = play.effective(after, rng) - after
        np.testing.assert_allclose(offset, -width * memory, atol=1e-9)
    # after a straight move longer than twice the width the memory is the move's sign
    np.testing.assert_allclose(
        motion_memory([0.0, 1e-3, 0, 0], [0.0, 0.0, 0, 1e-3], width), [0.0, 1.0, 0.0, -1.0]
    )


def test_the_memory_term_shifts_the_mixture() -> None:
    torch.manual_seed(1)
    model = ActuationMDN(n_tendons=4, n_components=2, width=8, memory_width=5e-4).eval()
    with torch.no_grad():
        model.memory_head.bias.fill_(0.7)
    rng = np.random.default_rng(5)
    d = rng.uniform(0, 0.01, (3, 4)).astype(np.float32)
    m = rng.uniform(-1, 1, (3, 4)).astype(np.float32)
    x = rng.normal(0, 1.0, (3, 4)).astype(np.float32)
    weights, means, tril, gain = (v.double().numpy() for v in model.parameters_in_metres(d))
    want = [
        np.log(
            sum(
                weights[b, k]
                * multivariate_normal(means[b, k] + gain[b] * m[b], tril[b, k] @ tril[b, k].T).pdf(
                    x[b]
                )
                for k in range(2)
            )
        )
        for b in range(3)
    ]
    got = model.log_prob(*(torch.from_numpy(v) for v in (d, x, m))).detach().double().numpy()
    np.testing.assert_allclose(got, want, rtol=1e-4)
    u, z = rng.random(3), rng.standard_normal((3, 4))
    shifted = model.sample_each(d, u, z, memory=m) - model.sample_each(d, u, z)
    np.testing.assert_allclose(shifted, gain * m, rtol=1e-5)
    assert ActuationMDN(**model.config).memory_width == 5e-4


ROBOT = {"name": "test robot", "length": 0.2, "tendons": [{"offset": 0.008}] * 4}


def _member(seed: int, memory_width: float | None, **kwargs) -> ActuationMDN:
    """A member with perturbed weights (so a weight lost in the file shows)."""
    torch.manual_seed(seed)
    net = ActuationMDN(
        n_tendons=4,
        input_mean=[0.01, 0.0, 0.005, 0.01],
        input_scale=[0.01, 0.02, 0.01, 0.015],
        offset_scale=[3e-4, 2e-4, 4e-4, 5e-4],
        robot_config=ROBOT,
        memory_width=memory_width,
        **kwargs,
    )
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return net.eval()


def _assert_same_member(a: ActuationMDN, b: ActuationMDN) -> None:
    assert a.config == b.config
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    for key in sa:
        assert torch.equal(sa[key], sb[key]), key
    rng = np.random.default_rng(8)
    d = rng.uniform(-0.01, 0.04, (6, 4)).astype(np.float32)
    for x, y in zip(a.parameters_in_metres(d), b.parameters_in_metres(d), strict=True):
        assert torch.equal(x, y)
    u, z, m = rng.random(5), rng.standard_normal((5, 4)), rng.uniform(-1, 1, (5, 6, 4))
    np.testing.assert_array_equal(
        a.sample_offsets(d, u, z, None if a.memory_width is None else m),
        b.sample_offsets(d, u, z, None if b.memory_width is None else m),
    )


def test_ensemble_round_trip_keeps_every_member(tmp_path: Path) -> None:
    members = [
        _member(0, 2.5e-4, n_components=3, width=16, depth=2),
        _member(1, 1e-3, n_components=2, width=8, depth=1, activation="tanh"),
        _member(2, None, n_components=1, width=4, depth=1),
    ]
    file = ActuationEnsemble(members).save(tmp_path / "ensemble.pt")
    assert file == tmp_path / "ensemble.pt" and file.is_file()
    back = ActuationEnsemble.load(file)
    assert len(back.members) == 3
    assert [m.memory_width for m in back.members] == [2.5e-4, 1e-3, None]
    assert back.n_tendons == 4 and back.robot_config == ROBOT
    for loaded, original in zip(back.members, members, strict=True):
        assert not loaded.training
        _assert_same_member(loaded, original)
    # the members differ from one another: the file did not store one member three times
    d = np.full((1, 4), 0.01, np.float32)
    means = [m.parameters_in_metres(d)[1][0, 0] for m in back.members]
    assert not torch.allclose(means[0], means[1])


def test_a_single_model_file_loads_as_an_ensemble_of_one(tmp_path: Path) -> None:
    single = _member(3, 5e-4, n_components=2, width=8, depth=1)
    back = ActuationEnsemble.load(single.save(tmp_path / "single.pt"))
    assert isinstance(back, ActuationEnsemble) and len(back.members) == 1
    _assert_same_member(back.members[0], single)
    assert back.robot_config == ROBOT and back.n_tendons == 4
    with pytest.raises(ValueError, match=r"not an actuation model file"):
        ActuationMDN.load(ActuationEnsemble([single]).save(tmp_path / "ensemble.pt"))


def test_ensemble_files_that_are_not_ensembles_are_refused(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"actuation model .*absent\.pt does not exist"):
        ActuationEnsemble.load(tmp_path / "absent.pt")
    network = MixtureDensityNetwork(4, 2, width=4, depth=1).save(tmp_path / "mdn.pt")
    with pytest.raises(
        ValueError, match=r"mdn\.pt: not an actuation model file \(format 'tdcr-mdn/network'\)"
    ):
        ActuationEnsemble.load(network)
    file = ActuationEnsemble([_member(4, None, width=4, depth=1)]).save(tmp_path / "e.pt")
    payload = torch.load(file, weights_only=True)
    torch.save({**payload, "version": payload["version"] + 1}, tmp_path / "newer.pt")
    with pytest.raises(ValueError, match=r"newer\.pt: actuation ensemble version 2, this code"):
        ActuationEnsemble.load(tmp_path / "newer.pt")
    torch.save({**payload, "members": []}, tmp_path / "empty.pt")
    with pytest.raises(ValueError, match=r"empty\.pt: an actuation ensemble file without members"):
        ActuationEnsemble.load(tmp_path / "empty.pt")
    single = torch.load(
        _member(5, None, width=4, depth=1).save(tmp_path / "s.pt"), weights_only=True
    )
    torch.save({**single, "version": 99}, tmp_path / "single-newer.pt")
    with pytest.raises(ValueError, match=r"actuation format version 99"):
        ActuationEnsemble.load(tmp_path / "single-newer.pt")


def test_ensemble_members_must_agree_on_the_tendons(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="at least one member"):
        ActuationEnsemble([])
    three = ActuationMDN(n_tendons=3, n_components=1, width=4, depth=1)
    with pytest.raises(ValueError, match="different tendon counts"):
        ActuationEnsemble([_member(6, None, width=4, depth=1), three])
    # a file whose member weights do not fit its config is not loaded silently
    file = ActuationEnsemble([_member(7, 5e-4, width=4, depth=1)]).save(tmp_path / "e.pt")
    payload = torch.load(file, weights_only=True)
    payload["members"][0]["config"]["width"] = 8
    torch.save(payload, tmp_path / "mismatch.pt")
    message = r"(?s)mismatch\.pt: member 0 does not match .*size mismatch"
    with pytest.raises(ValueError, match=message):
        ActuationEnsemble.load(tmp_path / "mismatch.pt")


def test_unreadable_files_are_refused_naming_the_file(tmp_path: Path) -> None:
    (tmp_path / "bytes.pt").write_bytes(b"not a torch file at all")
    with pytest.raises(ValueError, match=r"bytes\.pt: not a readable actuation model file"):
        ActuationEnsemble.load(tmp_path / "bytes.pt")
    file = ActuationEnsemble([_member(8, None, width=4, depth=1)]).save(tmp_path / "e.pt")
    (tmp_path / "cut.pt").write_bytes(file.read_bytes()[: file.stat().st_size // 2])
    for load in (ActuationEnsemble.load, ActuationMDN.load):
        with pytest.raises(ValueError, match=r"cut\.pt: not a readable actuation model file"):
            load(tmp_path / "cut.pt")
    torch.save([1, 2, 3], tmp_path / "list.pt")
    with pytest.raises(ValueError, match=r"list\.pt: not an actuation model file \(holds a list"):
        ActuationEnsemble.load(tmp_path / "list.pt")
    single = torch.load(
        _member(9, None, width=4, depth=1).save(tmp_path / "s.pt"), weights_only=True
    )
    single["config"]["depth"] = 3
    torch.save(single, tmp_path / "deeper.pt")
    with pytest.raises(ValueError, match=r"deeper\.pt: the model does not match"):
        ActuationMDN.load(tmp_path / "deeper.pt")
    payload = torch.load(file, weights_only=True)
    payload["support"] = torch.zeros(5, 3, dtype=torch.float64)
    torch.save(payload, tmp_path / "support.pt")
    with pytest.raises(ValueError, match=r"support\.pt: .*support must be finite \[N, 4\]"):
        ActuationEnsemble.load(tmp_path / "support.pt")


def test_mean_offsets_are_the_mixtures_means(model: ActuationMDN) -> None:
    """Against torch.distributions' mixture mean, plus the memory term."""
    from torch.distributions import Categorical, MixtureSameFamily, MultivariateNormal

    rng = np.random.default_rng(4)
    d = rng.uniform(-0.01, 0.04, (6, 4)).astype(np.float32)
    weights, means, tril, _ = model.parameters_in_metres(d)
    mixture = MixtureSameFamily(
        Categorical(probs=weights), MultivariateNormal(means, scale_tril=tril)
    )
    np.testing.assert_allclose(model.mean_offsets(d), mixture.mean.double().numpy(), rtol=1e-5)
    memory = _member(9, 5e-4, n_components=2, width=8, depth=1)
    m = rng.uniform(-1, 1, (6, 4))
    gain = memory.parameters_in_metres(d)[3].double().numpy()
    np.testing.assert_allclose(
        memory.mean_offsets(d, m), memory.mean_offsets(d) + gain * m, rtol=1e-12
    )


def test_the_ensembles_model_error_round_trips_and_is_checked(tmp_path: Path) -> None:
    members = [_member(10, 5e-4, width=4, depth=1)]
    a = np.array([[2.0, 0.5, 0, 0], [0.5, 1.0, 0, 0], [0, 0, 1.5, 0], [0, 0, 0, 0.0]]) * 1e-8
    back = ActuationEnsemble.load(ActuationEnsemble(members, model_error=a).save(tmp_path / "e.pt"))
    np.testing.assert_array_equal(back.model_error, a)
    assert (
        ActuationEnsemble.load(ActuationEnsemble(members).save(tmp_path / "n.pt")).model_error
        is None
    )
    for bad, message in (
        (np.eye(3) * 1e-8, r"model_error must be finite \[4, 4\] m\^2, got \(3, 3\)"),
        (a + np.triu(np.ones((4, 4)), 1) * 1e-8, r"model_error must be symmetric"),
        (np.diag([1e-8, -1e-8, 0, 0]), r"model_error must be positive semi-definite"),
        (np.full((4, 4), np.nan), r"model_error must be finite"),
    ):
        with pytest.raises(ValueError, match=message):
            ActuationEnsemble(members, model_error=bad)
