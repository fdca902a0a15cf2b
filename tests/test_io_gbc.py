"""GBC file: export -> load round trip, plain torch.load, schema errors, byte-identical re-save, upstream files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from _post_fixtures import walking_motion

from gbc_mj.derivatives import derive_kinematics
from gbc_mj.errors import FormatError, InvalidMotion
from gbc_mj.export.gbc import REQUIRED_KEYS, gbc_to_motion, load_gbc, save_gbc, to_gbc_dict
from gbc_mj.transforms import quat_angle_between

SHAPES = {"poses": (66,), "trans": (3,), "root_orient": (3,), "root_quat": (4,), "lin_vel": (3,),
          "lin_vel_orig": (3,), "ang_vel": (3,), "ang_vel_world": (3,), "project_gravity": (3,)}


def test_round_trip_keys_dtypes_shapes(tmp_path: Path) -> None:
    m = walking_motion(t=80).replace(cyclic_subseq=(5, 60), meta={"x": np.float64(1.5), "arr": np.arange(2)})
    p = save_gbc(tmp_path / "DS" / "subj" / "walk_poses.pkl", m, robot_name="toy", extra_meta={"config_hash": "ab"})
    raw = torch.load(p, map_location="cpu")  # plain load works
    assert set(REQUIRED_KEYS) <= set(raw)
    t, n, f = 80, 6, 2
    for k, tail in SHAPES.items():
        assert raw[k].shape == (t, *tail) and raw[k].dtype == torch.float32 and raw[k].device.type == "cpu", k
    for k in ("actions", "actions_vel", "actions_orig"):
        assert raw[k].shape == (t, n) and raw[k].dtype == torch.float32
    for k in ("foot_contact", "feet_contact", "foot_contact_sim"):
        assert raw[k].shape == (t, f) and set(raw[k].unique().tolist()) <= {0.0, 1.0}
    assert raw["foot_contact"].data_ptr() != raw["feet_contact"].data_ptr()  # no aliasing
    assert isinstance(raw["fps"], float) and raw["fps"] == 50.0 and raw["source_fps"] == 120.0
    assert raw["title"] == raw["name"] == "walk_poses" and raw["fpath"] == "DS/subj"
    assert raw["cyclic_subseq"] == (5, 60) and raw["dof_names"] == list(m.dof_names) and raw["robot"] == "toy"
    assert raw["meta"]["config_hash"] == "ab" and raw["meta"]["arr"] == [0, 1]
    k = derive_kinematics(m)
    np.testing.assert_allclose(raw["lin_vel"].numpy(), k.lin_vel_b, atol=1e-5)
    np.testing.assert_allclose(raw["actions_vel"].numpy(), k.joint_vel, atol=1e-4)
    np.testing.assert_allclose(raw["project_gravity"].numpy(), k.projected_gravity_b, atol=1e-6)
    assert np.linalg.norm(raw["root_orient"].numpy(), axis=1).max() <= np.pi + 1e-6  # canonical

    d = load_gbc(p)
    back = gbc_to_motion(d, list(m.dof_names))
    np.testing.assert_allclose(back.joint_pos, m.joint_pos, atol=1e-6)
    np.testing.assert_allclose(back.root_pos_w, m.root_pos_w, atol=1e-6)
    assert quat_angle_between(back.root_quat_w, m.root_quat_w).max() < 1e-3
    np.testing.assert_array_equal(back.foot_contact, m.foot_contact)
    np.testing.assert_array_equal(back.foot_contact_sim, m.foot_contact_sim)
    assert back.cyclic_subseq == (5, 60) and back.title == m.title and back.dt == pytest.approx(m.dt)
    # Re-export of the loaded motion keeps every key, dtype and shape.
    d2 = to_gbc_dict(back, robot_name="toy")
    for key, v in to_gbc_dict(m, robot_name="toy").items():
        if isinstance(v, torch.Tensor):
            assert d2[key].shape == v.shape and d2[key].dtype == v.dtype, key
        else:
            assert type(d2[key]) is type(v), key


def test_byte_identical_resave(tmp_path: Path) -> None:
    m = walking_motion(t=60)
    a = save_gbc(tmp_path / "a" / "clip.pkl", m, robot_name="toy").read_bytes()
    b = save_gbc(tmp_path / "b" / "other_name.pkl", m, robot_name="toy").read_bytes()
    assert a == b
    assert not list((tmp_path / "a").glob(".*tmp"))  # the temporary file is gone


def test_map_joints_by_name(tmp_path: Path) -> None:
    m = walking_motion(t=40)
    d = load_gbc(save_gbc(tmp_path / "c.pkl", m, robot_name="toy"))
    order = ["j3", "j0", "j5", "j1", "j2", "j4"]
    back = gbc_to_motion(d, order)
    np.testing.assert_allclose(back.joint_pos[:, 0], m.joint_pos[:, 3], atol=1e-6)
    with pytest.raises(FormatError, match=r"missing from the file: \['knee'\]"):
        gbc_to_motion(d, ["j0", "knee"])


def _write(path: Path, d: dict) -> Path:
    torch.save(d, path)
    return path


def test_bad_files(tmp_path: Path) -> None:
    m = walking_motion(t=40)
    good = to_gbc_dict(m, robot_name="toy")
    with pytest.raises(FormatError, match="no such file"):
        load_gbc(tmp_path / "missing.pkl")
    (tmp_path / "junk.pkl").write_bytes(b"not a zip")
    with pytest.raises(FormatError, match="junk.pkl"):
        load_gbc(tmp_path / "junk.pkl")
    cases = {
        "nokey": ({k: v for k, v in good.items() if k != "lin_vel"}, "missing keys \\['lin_vel'\\]"),
        "nan": ({**good, "trans": good["trans"].clone().fill_(float("nan"))}, "'trans' has NaN"),
        "shape": ({**good, "poses": good["poses"][:, :60]}, "'poses' has shape"),
        "tlen": ({**good, "lin_vel": good["lin_vel"][:-1]}, "T = 39"),
        "dtype": ({**good, "actions": good["actions"].to(torch.int64)}, "floating-point"),
        "fps": ({**good, "fps": -3.0}, "'fps' must be a positive"),
        "names": ({**good, "dof_names": ["a"]}, "dof_names"),
        "list": ([1, 2], "expected a dict"),
    }
    for name, (d, pat) in cases.items():
        with pytest.raises(FormatError, match=pat):
            load_gbc(_write(tmp_path / f"{name}.pkl", d))
    with pytest.raises(InvalidMotion, match="foot_contact"):
        to_gbc_dict(m.replace(foot_contact=None))


def test_upstream_file_is_accepted(tmp_path: Path) -> None:
    t = 30
    up = {"name": "walk_poses", "fps": 50, "trans": torch.zeros(t, 3), "root_orient": torch.zeros(t, 3),
          "actions": torch.zeros(t, 4), "actions_orig": torch.zeros(t, 4), "actions_vel": torch.zeros(t, 4),
          "cyclic_subseq": (np.int64(0), np.int64(0)), "feet_contact": torch.ones(t, 2),
          "lin_vel": torch.zeros(t, 3), "project_gravity": torch.zeros(t, 3)}
    d = load_gbc(_write(tmp_path / "up.pkl", up))
    assert d["fps"] == 50.0 and isinstance(d["fps"], float)
    assert torch.equal(d["foot_contact"], d["feet_contact"]) and d["title"] == "walk_poses"
    m = gbc_to_motion(d)
    assert m.num_frames == t and m.cyclic_subseq is None and m.foot_contact.all()
    with pytest.raises(FormatError, match="no 'dof_names'"):
        gbc_to_motion(d, ["a", "b", "c", "d"])
