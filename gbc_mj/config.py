"""PipelineConfig: the per-stage configs composed into one frozen object, with a stable hash.

Each stage owns its config dataclass next to its code (``AmassConfig`` in load/amass.py, ``BvhConfig`` in
load/bvh.py, ``PolishConfig`` in retarget/polish.py, ``CollisionConfig`` in retarget/collision.py, ``PostConfig``
in post/process.py, ``ContactFixConfig`` in post/contact_fix.py, ``DynamicsFixConfig`` in sim/dynamics_fix.py,
``ReplayConfig`` in sim/replay.py, ``CheckConfig`` in validate/checks.py). Defaults live in code.
A TOML file can override any field, nested tables included: ``[post.filter] cutoff_hz = 4.0`` (the dataclasses
are the schema).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gbc_mj.errors import ConfigError
from gbc_mj.export.formats import FORMATS
from gbc_mj.load.amass import AmassConfig
from gbc_mj.load.bvh import BvhConfig
from gbc_mj.post.contact_fix import ContactFixConfig
from gbc_mj.post.process import PostConfig
from gbc_mj.retarget.collision import CollisionConfig
from gbc_mj.retarget.polish import PolishConfig
from gbc_mj.sim.dynamics_fix import DynamicsFixConfig
from gbc_mj.sim.replay import ReplayConfig
from gbc_mj.validate.checks import CheckConfig

RERUN_MODES = ("all", "rejected", "none")  # convert --rerun: which clips get a TITLE.rrd


@dataclass(frozen=True)
class PipelineConfig:
    """Everything that decides a clip's outputs. Two runs with equal configs give identical files."""

    fps: float = 50.0  # output rate [Hz]; upstream GBC default (interpolate_fps = 50)
    method: str = "network"  # "network" (the shipped/given PoseTransformer) or "ik" (the reference solver)
    refine: bool = False  # run the IK refine step after the network
    polish: PolishConfig = field(default_factory=PolishConfig)  # Gauss–Newton step after the network
    collision: CollisionConfig = field(default_factory=CollisionConfig)  # self-collision, after contact_fix
    flipped: bool = False  # also write the left/right mirrored copy TITLE_flipped.pkl
    rerun: str = "none"  # TITLE.rrd per clip: "all", "rejected" (rejected and failed clips only) or "none"
    export: tuple[str, ...] = ()  # formats written beside each accepted .pkl (gbc_mj.export.formats.FORMATS)
    min_duration_s: float = 1.0  # shorter clips fail with a reason (spec E7: check after resampling)
    fix_contacts: bool = True  # plant stance feet flat on the floor, keep swing soles above it (post/contact_fix)
    amass: AmassConfig = field(default_factory=AmassConfig)
    post: PostConfig = field(default_factory=PostConfig)
    contact_fix: ContactFixConfig = field(default_factory=ContactFixConfig)
    # root shift that puts the multibody ZMP inside the support polygon, after self-collision (sim/dynamics_fix)
    dynamics_fix: DynamicsFixConfig = field(default_factory=DynamicsFixConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    checks: CheckConfig = field(default_factory=CheckConfig)
    bvh: BvhConfig = field(default_factory=BvhConfig)  # [bvh] up / scale / map: BVH axes, unit and joints

    def __post_init__(self) -> None:
        if not (0 < self.fps <= 1000):
            raise ConfigError(f"fps must be in (0, 1000] Hz, got {self.fps}")
        if self.method not in ("network", "ik"):
            raise ConfigError(f"method must be 'network' or 'ik', got {self.method!r}")
        if isinstance(self.rerun, bool):  # the old on/off flag
            object.__setattr__(self, "rerun", "all" if self.rerun else "none")
        if self.rerun not in RERUN_MODES:
            raise ConfigError(f"rerun must be one of {list(RERUN_MODES)}, got {self.rerun!r}")
        object.__setattr__(self, "export", tuple(dict.fromkeys(self.export)))
        bad = [f for f in self.export if f not in FORMATS]
        if bad:
            raise ConfigError(f"unknown export formats {bad}; valid: {list(FORMATS)}")

    def records(self, verdict: str) -> bool:
        """Whether a clip with this verdict gets a recording (``rerun`` mode)."""
        return self.rerun == "all" or (self.rerun == "rejected" and verdict in ("rejected", "failed"))

    def to_json(self) -> dict[str, Any]:
        return _jsonable(dataclasses.asdict(self))

    def hash(self) -> str:
        """sha256 of the canonical JSON of every field (the output-affecting ones; ``rerun`` included)."""
        blob = json.dumps(self.to_json(), sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


def _jsonable(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, float | int | str | bool) or o is None:
        return o
    return repr(o)


def _merge(current: Any, value: Any, where: str) -> Any:
    """``current`` (a dataclass) with the fields of the TOML table ``value`` replaced, recursively."""
    if not isinstance(value, dict):
        raise ConfigError(f"{where} must be a table")
    names = {f.name for f in dataclasses.fields(current)}
    changes = {}
    for k, v in value.items():
        if k not in names:
            raise ConfigError(f"{where}: unknown key {k!r}; valid: {', '.join(sorted(names))}")
        sub = getattr(current, k)
        changes[k] = _merge(sub, v, f"{where}.{k}") if dataclasses.is_dataclass(sub) else v
    try:
        return dataclasses.replace(current, **changes)
    except (TypeError, ValueError, ConfigError) as exc:  # a stage config's own validation names the field
        raise ConfigError(f"{where}: {exc}") from None


def load_pipeline_config(path: str | Path, **overrides: Any) -> PipelineConfig:
    """Read a TOML file whose tables are stage names (amass, bvh, post, replay, checks) and top-level keys."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read pipeline config: {exc}") from None
    base = PipelineConfig()
    kwargs: dict[str, Any] = {}
    for key, raw in data.items():
        if not hasattr(base, key):
            valid = ", ".join(f.name for f in dataclasses.fields(base))
            raise ConfigError(f"{path}: unknown key {key!r}; valid: {valid}")
        current = getattr(base, key)
        value = raw
        if key == "bvh" and isinstance(raw, dict) and isinstance(raw.get("map"), str):
            value = {**raw, "map": str(path.parent / raw["map"])}  # a map file is relative to this TOML
        kwargs[key] = _merge(current, value, f"{path}: [{key}]") if dataclasses.is_dataclass(current) else value
    kwargs.update(overrides)
    return dataclasses.replace(base, **kwargs)
