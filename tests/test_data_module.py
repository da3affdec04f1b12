"""MotionDataModule from the real configs: batch contract, windows, padding, determinism, epochs."""
from __future__ import annotations

import hydra
import numpy as np
import pytest
import torch

from glamr.data.datamodule import BATCH_KEYS, KeySampler

SMALL = ["data.num_sequences=10", "data.num_frames=[30,200]", "data.frames_per_epoch=1000", "data.batch_size=8",
         "data.val_windows=12"]


def _dm(cfg_factory, extra=()):
    cfg = cfg_factory("prepare", ["data=synthetic", *SMALL, *extra])
    return hydra.utils.instantiate(cfg.data, _recursive_=False), cfg


@pytest.mark.parametrize("window", [50, 100])
def test_batch_contract(cfg_factory, window):
    dm, cfg = _dm(cfg_factory, [f"+model.default_window={window}"])
    assert dm.window == window and cfg.data.window == window
    dm.prepare_data()
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    B, T = 8, window
    shapes = {"body_pose": (B, T, 23, 3), "body_pose_6d": (B, T, 23, 6), "root_orient": (B, T, 3),
              "root_orient_6d": (B, T, 6), "trans": (B, T, 3), "betas": (B, 4), "joints": (B, T, 24, 3),
              "joints_local": (B, T, 24, 3), "vis_mask": (B, T), "pad_mask": (B, T), "time": (B, T)}
    assert set(batch) == set(BATCH_KEYS)
    for k, shape in shapes.items():
        assert tuple(batch[k].shape) == shape, k
        assert batch[k].dtype == (torch.bool if k.endswith("_mask") else torch.float32), k
        if batch[k].is_floating_point():
            assert torch.isfinite(batch[k]).all(), k
    ctx = int(np.ceil(0.2 * window))
    assert batch["vis_mask"][:, :ctx].eq(batch["pad_mask"][:, :ctx]).all()  # context never occluded
    assert (~batch["vis_mask"] & batch["pad_mask"]).any()
    assert not (batch["vis_mask"] & ~batch["pad_mask"]).any()
    # 6D and axis-angle agree; world joints = local joints moved by the root transform
    from glamr.geometry import aa_to_rot6d

    torch.testing.assert_close(batch["body_pose_6d"], aa_to_rot6d(batch["body_pose"]), atol=1e-5, rtol=0)
    import roma

    R = roma.rotvec_to_rotmat(batch["root_orient"])
    pelvis = batch["joints_local"][..., :1, :]
    world = ((batch["joints_local"] - pelvis) @ R.transpose(-1, -2)) + pelvis + batch["trans"][..., None, :]
    torch.testing.assert_close(world, batch["joints"], atol=1e-4, rtol=0)
    assert len(dm.train_dataloader()) == int(np.ceil((1000 // window) / 8))


def test_padding_skip_and_determinism(cfg_factory):
    dm, _ = _dm(cfg_factory, ["data.window=100", "data.min_frames=20"])
    dm.setup()
    short = (dm.splits["train"].lengths < 100).sum()
    assert short > 0
    ds = dm.dataset("train")
    b1 = ds.__getitems__(list(range(64)))
    b2 = ds.__getitems__(list(range(64)))
    for k in BATCH_KEYS:
        assert torch.equal(b1[k], b2[k])
    assert (~b1["pad_mask"]).any()  # short sequences padded, flagged
    pad = b1["pad_mask"]
    n_real = pad.sum(1)
    assert (pad == (torch.arange(100)[None] < n_real[:, None])).all()  # real frames first
    dm2, _ = _dm(cfg_factory, ["data.window=100", "data.short_sequences=skip"])
    ds2 = dm2.dataset("train")
    assert ds2.num_short_skipped == short and ds2.__getitems__(list(range(64)))["pad_mask"].all()
    # val windows fixed; epochs differ for training
    v1 = next(iter(dm.val_dataloader()))
    v2 = next(iter(dm.val_dataloader()))
    assert torch.equal(v1["body_pose"], v2["body_pose"]) and torch.equal(v1["vis_mask"], v2["vis_mask"])
    s = KeySampler(5)
    s.set_epoch(0)
    e0 = list(s)
    s.set_epoch(1)
    assert list(s) != e0 and list(s) != e0  # a re-iteration without set_epoch moves on too


def test_workers_give_the_same_batches(cfg_factory):
    dm, _ = _dm(cfg_factory, ["data.num_workers=0"])
    dm.setup()
    dl0 = dm.train_dataloader()
    dm.num_workers = 1
    dl1 = dm.train_dataloader()
    a, b = next(iter(dl0)), next(iter(dl1))
    assert torch.equal(a["joints"], b["joints"]) and torch.equal(a["vis_mask"], b["vis_mask"])


def test_amass_datamodule_with_bad_files(cfg_factory, tmp_path, caplog):
    from test_data_amass import make_root

    root = make_root(tmp_path / "amass")
    cfg = cfg_factory("prepare", ["data=amass", f"data.root={root}", "data.window=30", "data.batch_size=4"])
    dm = hydra.utils.instantiate(cfg.data, _recursive_=False)
    with caplog.at_level("WARNING"):
        dm.prepare_data()
    assert caplog.text.count("; skipped") == 3  # one line per bad file
    caplog.clear()
    with caplog.at_level("WARNING"):
        dm.setup()
    assert "3 of 10 file(s) were skipped" in caplog.text and len(dm.skipped_files) == 3
    for split in ("train", "val", "test"):
        batch = next(iter(getattr(dm, f"{split}_dataloader")()))
        assert all(torch.isfinite(v).all() for v in batch.values() if v.is_floating_point())


def test_a_partial_source_config_takes_the_schema_defaults():
    """A source config that leaves keys out (a data=mix member, a library call) gets the typed schema's
    values, the same as the composed config, never a second set of defaults."""
    from glamr.config.data import AMASSDataConfig, BVHDataConfig, SyntheticDataConfig
    from glamr.data.sources import _get

    assert _get({"source": "synthetic"}, "num_sequences") == SyntheticDataConfig.num_sequences == 256
    assert _get({"source": "synthetic", "num_sequences": 8}, "num_sequences") == 8
    assert _get({"source": "amass"}, "up_axis") == AMASSDataConfig.up_axis == "z"
    assert _get({"source": "amass"}, "test_subsets") == ["Transitions", "SSM", "HumanEva"]
    assert _get({"source": "bvh"}, "up_axis") == BVHDataConfig.up_axis == "y"
    assert _get({"source": "bvh"}, "root") is None  # a required key without a value
    assert _get({"source": "bvh", "fps_override": None}, "fps_override", 5) is None  # given as null: kept
