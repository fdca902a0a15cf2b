"""Shared fixtures. Third-party data in ../shared is read through ``shared_dir`` and skipped when absent.

The built-in robots are compiled once per session (``g1``, ``h1``): a CompiledRobot is read-only (frozen, its
arrays unwriteable, ``model`` shared read-only by contract), so tests share it; a test that needs a robot of
its own (it edits the model, or checks what is built once per robot) compiles one and says why. Every cache a
test run writes (robot compiles, the built-in samples) goes to a session temp folder, never ``~/.cache``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from _replay_fixtures import clean_motion

from gbc_mj.robot.compile import compile_robot
from gbc_mj.robot.model import CompiledRobot
from gbc_mj.robot.registry import resolve_robot

os.environ.setdefault("MUJOCO_GL", "disable")

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session", autouse=True)
def _cache_in_tmp(tmp_path_factory: pytest.TempPathFactory):
    """``$GBC_MJ_CACHE`` (compile cache and built-in samples) in a temp folder for the whole session, and
    ``$XDG_CACHE_HOME`` too (matplotlib's font cache and any other XDG cache); a test that sets its own with
    ``monkeypatch`` overrides it for that test. Subprocesses the tests start inherit both."""
    mp = pytest.MonkeyPatch()
    mp.setenv("GBC_MJ_CACHE", str(tmp_path_factory.mktemp("gbc_mj_cache")))
    mp.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("xdg_cache")))
    yield
    mp.undo()


@pytest.fixture(scope="session")
def g1(_cache_in_tmp) -> CompiledRobot:
    """The built-in G1, compiled once per session (a module's own ``g1`` fixture takes precedence)."""
    return compile_robot(resolve_robot("g1"))


@pytest.fixture(scope="session")
def h1(_cache_in_tmp) -> CompiledRobot:
    """The built-in H1, compiled once per session."""
    return compile_robot(resolve_robot("h1"))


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
def clean(g1):
    """A 300-frame standing clip with upper-body sway on ``g1`` (:func:`_replay_fixtures.clean_motion`)."""
    return clean_motion(g1, 300)
