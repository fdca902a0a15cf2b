"""The CompiledRobot's holder of derived data: built once per robot, never shared, copied empty, freed with it."""

from __future__ import annotations

import copy
import gc
import pickle
import threading
import weakref

import numpy as np
from _replay_fixtures import clean_motion

from gbc_mj.robot.compile import compile_robot
from gbc_mj.robot.registry import resolve_robot
from gbc_mj.sim.replay import replay
from gbc_mj.validate.checks import CheckConfig, replay_contact_wrench


def _count_builds(calls: list[str]):
    def build(robot, tag: str) -> tuple[str, str]:
        calls.append(tag)
        return robot.name, tag
    return build


def test_entries_are_built_once_per_robot_and_key(g1) -> None:
    robot = copy.copy(g1)  # a copy gets its own, empty holder: the session robot's entries stay untouched
    assert len(robot.derived) == 0
    calls: list[str] = []
    build = _count_builds(calls)
    results = []
    threads = [threading.Thread(target=lambda t=t: results.append(robot.derived.get(build, "ab"[t % 2])))
               for t in range(8)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert sorted(calls) == ["a", "b"] and len(robot.derived) == 2  # 8 callers, 2 keys: 2 builds
    assert results.count(("g1", "a")) == 4 and robot.derived.get(build, "a") is robot.derived.get(build, "a")


def test_pickle_and_deepcopy_carry_the_fields_not_the_entries(g1) -> None:
    g1.derived.get(_count_builds([]), "warm")  # the original holds an entry; the copies must not
    for twin in (pickle.loads(pickle.dumps(g1)), copy.deepcopy(g1)):
        assert twin.name == g1.name and twin.dof_names == g1.dof_names and twin.model_hash == g1.model_hash
        np.testing.assert_array_equal(twin.joint_limits, g1.joint_limits)
        assert twin.model.nq == g1.model.nq and len(twin.derived) == 0
        assert twin.derived.get(lambda r: r) is twin  # the copy's holder builds for the copy, not the original


def test_a_dropped_robot_is_freed_without_the_cycle_collector() -> None:
    robot = compile_robot(resolve_robot("h1"))
    robot.derived.get(lambda r: np.zeros(3))
    ref = weakref.ref(robot)
    gc.disable()
    try:
        del robot
        assert ref() is None  # no robot <-> holder reference cycle keeps it (and its MjModel copies) alive
    finally:
        gc.enable()


def test_the_dynamics_memos_keep_no_robot_alive() -> None:
    """The per-clip memos of the inverse dynamics and the contact-wrench solve hold their inputs weakly: a
    robot dropped after a replay and the torque check is freed at once (no memo entry keeps it)."""
    robot = compile_robot(resolve_robot("g1"))
    rep = replay(robot, clean_motion(robot, 40))
    replay_contact_wrench(robot, rep, CheckConfig())
    ref = weakref.ref(robot)
    gc.disable()
    try:
        del robot
        assert ref() is None
    finally:
        gc.enable()
