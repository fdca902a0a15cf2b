"""Kinematic contact rule: speed and height gates, hysteresis, minimum duration, any number of feet."""

from __future__ import annotations

import numpy as np
import pytest

from gbc_mj.errors import ConfigError, InvalidMotion
from gbc_mj.post.contacts import ContactConfig, kinematic_contacts

DT = 0.02


def _foot(t: int, x: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = np.zeros((t, 1, 3))
    p[:, 0, 0] = x
    p[:, 0, 2] = z
    return p, z[:, None]


def test_stance_and_swing_any_feet() -> None:
    t = 100
    x = np.zeros(t)
    z = np.zeros(t)
    x[40:60] = np.linspace(0, 0.4, 20)  # swing: 1 m/s, lifted
    x[60:] = 0.4
    z[40:60] = 0.1 * np.sin(np.linspace(0, np.pi, 20))
    p, h = _foot(t, x, z)
    p3 = np.concatenate([p, p, p], axis=1)
    h3 = np.concatenate([h, h + 1.0, h], axis=1)  # foot 1 always high
    c = kinematic_contacts(p3, h3, DT)
    assert c.shape == (t, 3) and c.dtype == bool
    assert c[:38, 0].all() and c[62:, 0].all() and not c[42:58, 0].any()
    assert not c[:, 1].any()
    np.testing.assert_array_equal(c[:, 0], c[:, 2])


def test_hysteresis_no_chatter_near_threshold() -> None:
    t = 200
    speed = 0.4 + 0.05 * np.sign(np.sin(np.arange(t)))  # between on (0.3) and off (0.5): keeps its state
    speed[:20] = 0.0
    x = np.cumsum(speed) * DT
    p, h = _foot(t, x, np.zeros(t))
    c = kinematic_contacts(p, h, DT)
    assert c[5:, 0].all()  # stance held through the noisy band
    p2, h2 = _foot(t, 1.0 * np.arange(t) * DT, np.zeros(t))
    assert not kinematic_contacts(p2, h2, DT).any()  # 1 m/s everywhere: never stance


def test_min_duration_drops_blips_and_fps_independent() -> None:
    for dt in (0.02, 1 / 120):
        t = int(2.0 / dt)
        x = np.arange(t) * dt * 1.0  # 1 m/s
        stop = slice(t // 2, t // 2 + max(1, int(0.03 / dt)))  # 30 ms stop < 60 ms minimum
        v = np.ones(t)
        v[stop] = 0.0
        x = np.cumsum(v) * dt
        p, h = _foot(t, x, np.zeros(t))
        assert not kinematic_contacts(p, h, dt).any(), dt
        v[t // 2: t // 2 + int(0.2 / dt)] = 0.0  # a 200 ms stop is a contact at any rate
        p, h = _foot(t, np.cumsum(v) * dt, np.zeros(t))
        c = kinematic_contacts(p, h, dt)[:, 0]
        assert c.sum() * dt == pytest.approx(0.2, abs=4 * dt)


def test_sole_offset_and_bad_input() -> None:
    t = 50
    p, h = _foot(t, np.zeros(t), np.full(t, 0.04))
    assert not kinematic_contacts(p, h, DT).any()
    assert kinematic_contacts(p, h, DT, ContactConfig(sole_offset_m=0.03)).all()
    with pytest.raises(InvalidMotion, match=r"\(T, F, 3\)"):
        kinematic_contacts(p[:, :, :2], h, DT)
    with pytest.raises(ConfigError, match="speed_on"):
        ContactConfig(speed_on_mps=0.6, speed_off_mps=0.5)
