"""Stance labels of the human source: bridged double support, kept flights, the container's checks."""

from __future__ import annotations

import numpy as np
import pytest

from gbc_mj.errors import ConfigError, InvalidMotion
from gbc_mj.load.amass import motion_from_arrays
from gbc_mj.post.human_contacts import _fill_nonballistic_gaps, human_contacts
from gbc_mj.samples import sample_clips
from gbc_mj.types import HumanContacts

DT = 0.02


def test_gap_between_stance_phases_is_filled_unless_free_fall() -> None:
    """A walk's double support mislabelled as 'no foot down' is support (the pelvis accelerates up), a jump's
    flight (free fall) stays a flight; only the take-off and landing frames that are pushed are filled."""
    t = 40
    heel = np.zeros((t, 2), dtype=bool)
    heel[:15, 0] = True
    heel[25:, 1] = True
    toe = np.zeros_like(heel)
    heights = np.full((2, 2, t), 0.02)
    heights[0, :, 15:25] = 0.03  # the left foot is the lower one in the gap
    tt = np.arange(t) * DT
    walk_z = 0.9 + 0.02 * np.cos(2 * np.pi * tt / (40 * DT))  # CoM low in the gap: upward acceleration
    h1, t1 = heel.copy(), toe.copy()
    _fill_nonballistic_gaps(h1, t1, heights, walk_z, DT, tol_mps2=3.0)
    assert (h1 | t1).any(axis=1).all()  # the gap is support now
    assert (h1[15:25, 1] | t1[15:25, 1]).all() and not (h1[15:25, 0] | t1[15:25, 0]).any()  # by the lower foot
    jump_z = 0.9 + np.where((tt >= 15 * DT) & (tt < 25 * DT),
                            0.5 * 9.81 * (tt - 15 * DT) * (25 * DT - tt), 0.0)  # a parabola: free fall
    h2, t2 = heel.copy(), toe.copy()
    _fill_nonballistic_gaps(h2, t2, heights, jump_z, DT, tol_mps2=3.0)
    air = ~(h2 | t2).any(axis=1)
    assert air[17:23].all()  # the flight's interior stays a flight
    assert not air[:15].any() and not air[25:].any()


def test_human_stance_labels_walk_and_jump_samples() -> None:
    """Source-side labels: walks never leave the ground and have double support; jumps keep their flights."""
    clips = sample_clips(50.0)
    for name in ("walk", "walk_slow", "turn_left", "jump"):
        h = motion_from_arrays(clips[name], source_path=f"{name}.npz", target_fps=50.0)
        st = human_contacts(h, 0.84).stance
        if name.startswith("jump"):
            assert (~st.any(axis=1)).sum() >= 5  # at least one judged flight (0.1 s)
        else:
            assert st.any(axis=1).all() and st.all(axis=1).mean() > 0.05


def test_labels_are_measured_at_the_robot_size() -> None:
    """Speeds and heights are scaled to the robot: a smaller robot (scale < 1) sees slower, lower feet, so its
    labels hold stance at least as long; the scale is recorded and must be positive."""
    h = motion_from_arrays(sample_clips(50.0)["walk"], source_path="walk.npz", target_fps=50.0)
    big, small = human_contacts(h, 1.0), human_contacts(h, 0.5)
    assert big.scale == 1.0 and small.scale == 0.5 and big.num_frames == h.num_frames
    assert small.stance.sum() >= big.stance.sum()
    assert np.array_equal(big.foot_pitch_rad, small.foot_pitch_rad)  # angles do not scale
    with pytest.raises(ConfigError, match="scale"):
        human_contacts(h, 0.0)


def test_container_checks_shapes_and_freezes() -> None:
    ok = HumanContacts(np.zeros((5, 2), bool), np.ones((5, 2), bool), np.zeros((5, 2)), 0.8)
    assert ok.stance.all() and not ok.heel.flags.writeable
    with pytest.raises(InvalidMotion, match="toe"):
        HumanContacts(np.zeros((5, 2), bool), np.zeros((4, 2), bool), np.zeros((5, 2)), 0.8)
    with pytest.raises(InvalidMotion, match="foot_pitch_rad"):
        HumanContacts(np.zeros((5, 2), bool), np.zeros((5, 2), bool), np.full((5, 2), np.nan), 0.8)
    with pytest.raises(InvalidMotion, match="scale"):
        HumanContacts(np.zeros((5, 2), bool), np.zeros((5, 2), bool), np.zeros((5, 2)), -1.0)
