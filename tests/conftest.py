"""Shared fixtures. Third-party data in ../shared is read through ``shared_dir`` and skipped when absent."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from _replay_fixtures import clean_motion, g1_robot

os.environ.setdefault("MUJOCO_GL", "disable")

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """../shared beside the repo (read-only third-party models and motions); skip when absent."""
    for cand in (REPO_ROOT.parent / "shared", Path(os.environ.get("GBC_MJ_SHARED", "/nonexistent"))):
        if (cand / "models").is_dir():
            return cand
    pytest.skip("../shared (third-party models and motions) is not present")


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


@pytest.fixture(scope="module")
def g1(tmp_path_factory):
    """The built-in G1, compiled once per test module (a module's own ``g1`` fixture takes precedence)."""
    return g1_robot(tmp_path_factory.mktemp("robots"))


@pytest.fixture(scope="module")
def clean(g1):
    """A 300-frame standing clip with upper-body sway on ``g1`` (:func:`_replay_fixtures.clean_motion`)."""
    return clean_motion(g1, 300)
