"""CloudDataModule: batch shapes, seeding, splits by configuration, bad data sets."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from tdcr_mdn.data import DataFormatError, load_split
from tdcr_mdn.data.datamodule import CloudDataModule
from tdcr_mdn.data.toy import write_toy_dataset


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_toy_dataset(tmp_path_factory.mktemp("dm") / "toy", n_train=30, n_test=6)


def test_batches_shapes_split_and_points_come_from_their_cloud(data: Path) -> None:
    dm = CloudDataModule(data, batch_size=8, points_per_config=16, eval_points_per_config=24)
    dm.setup(None)
    assert set(dm.train_configs).isdisjoint(dm.val_configs)
    assert dm.train_configs.size + dm.val_configs.size == 30 and dm.val_configs.size == 3
    batches = list(dm.train_dataloader())
    assert len(batches) == len(dm.train_dataloader()) == 4
    b = batches[0]
    assert b["tendon_displacements"].shape == (8, 4) and b["points"].shape == (8, 16, 3)
    assert b["points"].dtype == torch.float32
    split = load_split(data / "train")
    seen = {tuple(np.round(split.configs[i], 7)): i for i in range(split.n_configs)}
    for d, pts in zip(b["tendon_displacements"].numpy(), b["points"].numpy(), strict=True):
        i = seen[tuple(np.round(d, 7))]
        assert i in set(dm.train_configs)
        cloud = split.cloud(i)
        # every sampled point is a point of that configuration's cloud
        dist = np.abs(pts[:, None, :] - cloud[None]).sum(-1).min(1)
        assert float(dist.max()) == 0.0
    val = list(dm.val_dataloader())
    assert sum(v["points"].shape[0] for v in val) == 3 and val[0]["points"].shape[1] == 24
    test = list(dm.test_dataloader())
    assert sum(t["points"].shape[0] for t in test) == 6


def test_seeded_and_epoch_dependent(data: Path) -> None:
    def first(seed: int) -> torch.Tensor:
        dm = CloudDataModule(data, batch_size=4, points_per_config=8, seed=seed)
        dm.setup("fit")
        return next(iter(dm.train_dataloader()))["points"], dm

    a, dm = first(0)
    b, _ = first(0)
    c, _ = first(1)
    torch.testing.assert_close(a, b)
    assert not torch.equal(a, c)
    loader = dm.train_dataloader()
    again = next(iter(loader))["points"]
    torch.testing.assert_close(a, again)  # same epoch -> same batches
    val1 = next(iter(dm.val_dataloader()))["points"]
    val2 = next(iter(dm.val_dataloader()))["points"]
    torch.testing.assert_close(val1, val2)  # validation sample is fixed


def test_normalisation_statistics(data: Path) -> None:
    dm = CloudDataModule(data)
    dm.setup("fit")
    norm = dm.normalisation
    split = load_split(data / "train")
    pts = np.concatenate([split.cloud(int(i)) for i in dm.train_configs])
    np.testing.assert_allclose(norm["output_mean"], pts.mean(0), atol=2e-3)
    np.testing.assert_allclose(norm["output_scale"], pts.std(0), rtol=0.1)
    assert len(norm["input_mean"]) == 4 and min(norm["input_scale"]) > 0


def test_tendon_count_mismatch_is_an_error(tmp_path: Path, data: Path) -> None:
    dm = CloudDataModule(data, n_tendons=6)
    with pytest.raises(ValueError, match="has 4 tendons, the model/robot expects n_tendons=6"):
        dm.setup("fit")
    other = write_toy_dataset(tmp_path / "three", n_train=4, n_test=2, n_tendons=3)
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    (mixed / "train").symlink_to(data / "train")
    (mixed / "test").symlink_to(other / "test")
    with pytest.raises(ValueError, match="3 tendons, the training split has 4"):
        CloudDataModule(mixed).setup(None)


def test_format_version_mismatch_is_an_error(tmp_path: Path) -> None:
    path = write_toy_dataset(tmp_path / "old", n_train=4, n_test=2)
    meta_file = path / "train" / "meta.json"
    meta = json.loads(meta_file.read_text())
    meta["format_version"] = 99
    meta_file.write_text(json.dumps(meta))
    with pytest.raises(DataFormatError, match="format_version 99"):
        CloudDataModule(path).setup("fit")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"batch_size": 0}, "batch_size=0"),
        ({"val_fraction": 1.0}, "val_fraction=1.0"),
        ({"points_per_config": 2.5}, "points_per_config=2.5"),
    ],
)
def test_bad_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        CloudDataModule("nowhere", **kwargs)
