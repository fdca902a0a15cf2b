"""Small AMASS-style input folders cut from the built-in sample clips (not a test module)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from gbc_mj.samples import sample_clips


def write_sample_dataset(root: Path, names: Sequence[str], folder: Callable[[int], str],
                         seconds: float = 2.0) -> Path:
    """The first ``seconds`` of each sample clip in ``names`` as ``root / folder(k) / NAME_poses.npz`` (k the
    clip's index in ``names``); returns ``root``."""
    clips = sample_clips()
    for k, name in enumerate(names):
        arrays = dict(clips[name])
        n = int(seconds * float(arrays["mocap_framerate"]))
        for key in ("poses", "trans"):
            arrays[key] = arrays[key][:n]
        sub = root / folder(k)
        sub.mkdir(parents=True, exist_ok=True)
        np.savez(sub / f"{name}_poses.npz", **arrays)
    return root
