"""Built-in procedural sample clips: layout, determinism, ground contact without sliding, plausible ranges."""

from __future__ import annotations

import numpy as np
import pytest

from gbc_mj.human.fk import human_fk
from gbc_mj.human.skeleton import builtin_skeleton
from gbc_mj.io.amass import load_amass
from gbc_mj.samples import DEFAULT_SPECS, SampleSpec, _HEEL_BACK, sample_clips, varied_specs, write_samples
from gbc_mj.transforms import quat_rotate

FPS = 60.0  # lower than the default 120 Hz to keep the test fast; the planner is rate-independent


@pytest.fixture(scope="module")
def clips():
    return sample_clips(FPS)


def _sole_points(v):
    """FK on the built-in skeleton -> heel and ball-of-foot floor points (T, 2 feet, 2 points, 3)."""
    sk = builtin_skeleton()
    r = sk.rest_joints_smpl
    p = v["poses"]
    t = p.shape[0]
    pos, q = human_fk(p[:, :3], p[:, 3:66].reshape(t, 21, 3), v["trans"], sk)
    ah = r[7, 1] - sk.floor_y
    out = np.zeros((t, 2, 2, 3))
    for f in (0, 1):
        a, g = pos[:, 7 + f], q[:, 7 + f]
        out[:, f, 0] = a + quat_rotate(g, np.array([0.0, -ah, -_HEEL_BACK]))
        out[:, f, 1] = a + quat_rotate(g, r[10 + f] - r[7 + f] - [0.0, r[10, 1] - sk.floor_y, 0.0])
    return pos, out


def test_layout_and_determinism(clips):
    names = [s.name for s in DEFAULT_SPECS]
    assert list(clips) == names and 10 <= len(names) <= 15
    total = 0.0
    for v in clips.values():
        t = v["poses"].shape[0]
        assert v["poses"].shape == (t, 156) and v["poses"].dtype == np.float64
        assert v["trans"].shape == (t, 3) and v["betas"].shape == (16,)
        assert float(v["mocap_framerate"]) == FPS and str(v["gender"]) == "neutral"
        assert np.isfinite(v["poses"]).all() and np.isfinite(v["trans"]).all()
        total += (t - 1) / FPS
    assert total < 60.0
    again = sample_clips(FPS)
    for k in clips:
        np.testing.assert_array_equal(clips[k]["poses"], again[k]["poses"])
    other = sample_clips(FPS, seed=1)
    assert not np.allclose(other["walk"]["trans"], clips["walk"]["trans"])


def test_feet_grounded_and_not_sliding(clips):
    for name, v in clips.items():
        pos, sole = _sole_points(v)
        low = sole[..., 2].min(axis=2)  # (T, 2) lowest sole point per foot
        assert low.min() == pytest.approx(0.0, abs=2e-3), name  # feet reach the floor, never sink
        # While a sole point is on the floor it does not slide (touch-down/lift-off frames excluded by 1 mm).
        step = np.linalg.norm(np.diff(sole[..., :2], axis=0), axis=-1) * FPS
        speed = np.minimum(np.concatenate((step[:1], step)), np.concatenate((step, step[-1:])))
        on = sole[..., 2] < 1e-3
        assert (speed[on].max() if on.any() else 0.0) < 0.05, name
        flight = (low > 0.01).all(axis=1)
        if name.startswith(("jog", "jump")):
            assert flight.any(), name
        else:
            assert not flight.any(), name
        assert 0.5 < pos[:, 0, 2].min() and pos[:, 0, 2].max() < 1.3, name


def test_plausible_joint_ranges(clips):
    for name, v in clips.items():
        aa = v["poses"][:, :66].reshape(-1, 22, 3)
        knee = aa[:, [4, 5], 0]  # knees flex about +x only
        assert knee.min() > -1e-6 and knee.max() < 2.4, name
        assert np.abs(aa[:, [4, 5], 1:]).max() < 1e-6, name
        assert np.linalg.norm(aa[:, 1:], axis=-1).max() < np.pi, name
    walk = clips["walk"]["trans"]
    assert 4.0 < np.linalg.norm(walk[-1, :2] - walk[0, :2]) < 7.0


def test_write_samples_roundtrip(tmp_path):
    specs = (SampleSpec("w", "walk", 2.0, speed=1.0, step_length=0.5), DEFAULT_SPECS[0])
    paths = write_samples(tmp_path, fps=FPS, specs=specs)
    assert [p.name for p in paths] == ["w_poses.npz", "stand_poses.npz"]
    m = load_amass(paths[0], target_fps=None)
    assert m.num_frames == int(2.0 * FPS) + 1 and m.gender == "neutral" and m.source_fps == FPS
    assert not list(tmp_path.glob(".*tmp"))
    v = varied_specs(4, seed=3)
    assert len({s.name for s in v}) == 4 and v == varied_specs(4, seed=3)
