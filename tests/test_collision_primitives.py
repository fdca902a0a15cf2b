"""The built-in robots' collision primitives against Unitree's link meshes
(validation/collision_primitives.py): the STL reader, and no primitive of the links a hanging or swinging
arm passes (pelvis, hips and thighs, torso, the arm links themselves) laterally fatter than the real link
where it is."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
LATERAL_TOL_M = 0.005  # primitives may reach this far past the mesh's cross-section sideways (round vs flat)
ARM_ZONE = ("pelvis", "hip", "torso", "shoulder", "elbow", "wrist")  # links a hanging or swinging arm passes


def _module():
    spec = importlib.util.spec_from_file_location("collision_primitives",
                                                  REPO / "validation" / "collision_primitives.py")
    mod = sys.modules.get(spec.name)
    if mod is None:
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod  # its dataclasses look their module up there
        assert spec.loader is not None
        spec.loader.exec_module(mod)
    return mod


def test_stl_reader_binary_and_ascii(tmp_path: Path) -> None:
    mod = _module()
    tri = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 1], [1, 0, 1], [0, 1, 1]]], dtype=np.float32)
    rec = np.zeros(2, dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = tri
    binary = tmp_path / "b.stl"
    binary.write_bytes(b"solid looks-like-ascii".ljust(80, b" ") + np.uint32(2).tobytes() + rec.tobytes())
    ascii_ = tmp_path / "a.stl"
    body = "".join("facet normal 0 0 1\n outer loop\n" + "".join(f"  vertex {x} {y} {z}\n" for x, y, z in t)
                   + " endloop\nendfacet\n" for t in tri)
    ascii_.write_text(f"solid t\n{body}endsolid t\n")
    for path in (binary, ascii_):
        np.testing.assert_allclose(mod.read_stl(path), tri.reshape(-1, 3))


@pytest.mark.parametrize("robot", ["g1", "h1"])
def test_arm_zone_primitives_not_fatter_than_the_links(robot: str, shared_dir: Path) -> None:
    rows = _module().measure(robot, shared_dir)
    zone = [r for r in rows if any(k in r.link for k in ARM_ZONE)]
    assert len(zone) >= 12
    for r in zone:
        for side in ("+y", "-y"):
            assert r.span_excess_m[side] <= LATERAL_TOL_M, (r.link, side, r.span_excess_m)
