"""Checkpoints: round trip, weights_only loading, refusal for another robot, corrupt files."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gbc_mj.errors import CheckpointError
from gbc_mj.human.skeleton import builtin_skeleton
from gbc_mj.retarget.checkpoint import load_checkpoint, make_meta, read_checkpoint, save_checkpoint
from gbc_mj.retarget.network import NetConfig, PoseTransformer, finite_limits, predict

SMALL = NetConfig(num_tokens=4, d_model=16, num_heads=2, dim_ff=16, head_hidden=16)


def _net_and_meta(robot):
    sk = builtin_skeleton()
    net = PoseTransformer(finite_limits(robot.joint_limits), SMALL, skeleton_rest=sk.rest_joints_smpl * 0.8)
    meta = make_meta(robot, SMALL, scale=0.8, trans_scale=0.79, skeleton_rest=sk.rest_joints_smpl,
                     extra={"train": {"epochs": np.int64(3), "stats": {"mean": np.float32(1.5)}}})
    return net, meta


def test_round_trip_same_outputs(g1, tmp_path) -> None:
    net, meta = _net_and_meta(g1)
    path = save_checkpoint(tmp_path / "g1.pt", net, meta)
    obj = torch.load(path, map_location="cpu", weights_only=True)  # no pickled code needed
    assert obj["meta"]["train"]["epochs"] == 3 and isinstance(obj["meta"]["train"]["stats"]["mean"], float)
    net2, meta2 = load_checkpoint(path, g1)
    x = np.random.default_rng(0).normal(size=(50, 63)) * 0.4
    assert np.allclose(predict(net, x), predict(net2, x))
    assert meta2["dof_names"] == list(g1.dof_names) and meta2["robot"] == "g1"
    assert not list(tmp_path.glob(".*tmp"))  # atomic write left no temporary file


def test_refused_for_another_robot(g1, h1, tmp_path) -> None:
    net, meta = _net_and_meta(g1)
    path = save_checkpoint(tmp_path / "g1.pt", net, meta)
    with pytest.raises(CheckpointError, match="g1.pt"):
        load_checkpoint(path, h1)


def test_refused_for_changed_kinematics(g1, tmp_path) -> None:
    net, meta = _net_and_meta(g1)
    meta["kinematic_fingerprint"] = "0" * 16
    path = save_checkpoint(tmp_path / "other.pt", net, meta)
    with pytest.raises(CheckpointError, match="different robot model"):
        load_checkpoint(path, g1)


@pytest.mark.parametrize("content", [b"", b"not a zip file at all", b"PK\x03\x04garbage"])
def test_corrupt_files(g1, tmp_path, content: bytes) -> None:
    path = tmp_path / "bad.pt"
    path.write_bytes(content)
    with pytest.raises(CheckpointError, match="bad.pt"):
        load_checkpoint(path, g1)


def test_truncated_checkpoint(g1, tmp_path) -> None:
    net, meta = _net_and_meta(g1)
    path = save_checkpoint(tmp_path / "t.pt", net, meta)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="t.pt"):
        load_checkpoint(path, g1)


class _Evil:
    def __reduce__(self):
        return (print, ("pwned",))


def test_pickled_code_is_not_executed(g1, tmp_path) -> None:
    path = tmp_path / "evil.pt"
    torch.save({"format": "gbc_mj.pose_transformer", "state_dict": {}, "meta": {"x": _Evil()}}, path)
    with pytest.raises(CheckpointError, match="evil.pt"):
        read_checkpoint(path)


def test_wrong_layout_and_missing_file(g1, tmp_path) -> None:
    path = tmp_path / "plain.pt"
    torch.save({"weights": torch.zeros(3)}, path)
    with pytest.raises(CheckpointError, match="not a gbc_mj PoseTransformer checkpoint"):
        load_checkpoint(path, g1)
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt", g1)


def test_mismatched_weights(g1, tmp_path) -> None:
    net, meta = _net_and_meta(g1)
    meta["net_config"] = dict(meta["net_config"], d_model=32)
    path = save_checkpoint(tmp_path / "mm.pt", net, meta)
    with pytest.raises(CheckpointError, match="do not match"):
        load_checkpoint(path, g1)
