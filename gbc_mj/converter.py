"""The specification's API: ``AMASSActionConverterCfg`` and ``AMASSActionConverter.convert(...)``.

Users of the GBC specification (shared/spec/gbc-converter-spec.md) recognise these names and arguments; the work
is done by :mod:`gbc_mj.pipeline`, so the spec API and ``gbc-mj convert`` produce identical files. Where the spec
is wrong the correct behaviour is built (docs/spec-deviations.md); the differences visible here:

- ``fps`` of the output is ``interpolate_fps`` (spec A1), every derivative and filter uses it (A9).
- ``foot_names`` must be feet declared in the robot config (contacts come from the robot's foot geometry in the
  MuJoCo replay, B1-B4); they select and order nothing else. An unknown name raises ``ConfigError``.
- ``floor_contact_offset_map`` {body: (3,) offset} moves the foot reference point (``<foot>_site``) of the foot
  on that body (B3); ``foot_ground_offset`` is the sole offset below that point, used in the contact height
  gate (B5). Ground alignment itself uses the collision geometry in the simulator (B6).
- ``data_correction_path`` (the ACCAD BVH correction upstream) is not supported: it raises ``ConfigError``
  rather than silently doing nothing.
- ``nan_check``: NaN is always detected and never saved (E6). ``True`` repairs short gaps by interpolation,
  ``False`` rejects any clip with a NaN.
- The cyclic span is only stored (``cyclic_subseq``), never used to repeat the poses before the network (D5).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gbc_mj.config import PipelineConfig
from gbc_mj.errors import ConfigError
from gbc_mj.pipeline import convert_dataset
from gbc_mj.robot.registry import resolve_robot


@dataclass(frozen=True)
class AMASSActionConverterCfg:
    """The spec's converter configuration, with the fields that exist in gbc_mj.

    Attributes:
        urdf_path: robot: a built-in name (``"g1"``) or a URDF/xacro/MJCF path.
        dataset_path: AMASS root folder (``<root>/<dataset>/<subject>/<seq>.npz``) or one file.
        export_path: output folder.
        pose_transformer_path: checkpoint; None = the robot's shipped one. ``method="ik"`` needs none.
        specialize_dir: glob fragments relative to ``dataset_path`` (e.g. ``"ACCAD/*"``), matched recursively.
        interpolate_fps: output rate [Hz].
        robot_config: robot.toml for a robot given by path.
        packages: {package: folder} for package:// and $(find).
        workers: processes (None = all cores).
        pipeline: every other stage setting.
    """

    urdf_path: str = "g1"
    dataset_path: str = ""
    export_path: str = "out"
    pose_transformer_path: str | None = None
    specialize_dir: Sequence[str] = ()
    exclude_dir: Sequence[str] = ()
    interpolate_fps: float = 50.0
    method: str = "network"
    robot_config: str | None = None
    packages: Mapping[str, str] = field(default_factory=dict)
    workers: int | None = None
    device: str = "cpu"  # F7: CPU default; inference is fast enough on the CPU
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)


class AMASSActionConverter:
    """``AMASSActionConverter(cfg).convert(foot_names, ...)`` -> the manifest dict (see the CLI contract)."""

    def __init__(self, cfg: AMASSActionConverterCfg, **_: Any) -> None:
        if not cfg.dataset_path:
            raise ConfigError("AMASSActionConverterCfg.dataset_path is empty")
        self.cfg = cfg

    def _robot_options(self) -> dict[str, Any]:
        opts: dict[str, Any] = {}
        if self.cfg.robot_config:
            opts["config"] = self.cfg.robot_config
        if self.cfg.packages:
            opts["packages"] = dict(self.cfg.packages)
        return opts

    def convert(self, foot_names: Sequence[str], min_subseq_ratio: float = 0.2,  # noqa: PLR0917 (the spec's API)
                data_correction_path: str | None = None, data_correction_keys: Mapping[str, str] | None = None,
                add_flipped_data: bool = False,
                floor_contact_offset_map: Mapping[str, Any] | None = None,
                foot_ground_offset: float = 0.0, nan_check: bool = False) -> dict[str, Any]:
        """Convert the dataset; arguments as in the spec (differences in the module docstring)."""
        if data_correction_path is not None or data_correction_keys:
            raise ConfigError("data_correction_path/data_correction_keys (upstream's ACCAD BVH correction) are not "
                              "supported by gbc_mj; convert the BVH itself with gbc-mj convert --input FILE.bvh")
        spec = resolve_robot(self.cfg.urdf_path, **self._robot_options())
        known = [f.name for f in spec.feet]
        bodies = {f.body: f.name for f in spec.feet}
        for name in foot_names:
            if name not in known and name not in bodies:
                raise ConfigError(f"foot {name!r} is not a foot of robot {spec.name!r}; feet: {known} "
                                  f"(bodies {sorted(bodies)})")
        robot_options = self._robot_options()
        if floor_contact_offset_map:
            robot_options["foot_site_overrides"] = {
                bodies.get(k, k): tuple(float(v) for v in np.asarray(off, dtype=float).reshape(3))
                for k, off in floor_contact_offset_map.items()
            }
        p = self.cfg.pipeline
        post = dataclasses.replace(
            p.post,
            loops=dataclasses.replace(p.post.loops, min_subseq_ratio=float(min_subseq_ratio)),
            contacts=dataclasses.replace(p.post.contacts, sole_offset_m=float(foot_ground_offset)),
            nan_max_gap_frames=p.post.nan_max_gap_frames if nan_check else 0,
        )
        amass = p.amass if nan_check else dataclasses.replace(p.amass, max_gap_s=0.0)
        cfg = dataclasses.replace(p, fps=float(self.cfg.interpolate_fps), method=self.cfg.method,
                                  flipped=bool(add_flipped_data), post=post, amass=amass)
        return convert_dataset(Path(self.cfg.dataset_path), Path(self.cfg.export_path), robot=self.cfg.urdf_path,
                               cfg=cfg, ckpt=self.cfg.pose_transformer_path, include=self.cfg.specialize_dir,
                               exclude=self.cfg.exclude_dir, workers=self.cfg.workers,
                               robot_options=robot_options or None)

