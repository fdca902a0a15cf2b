"""Robot specs and configs: :class:`RobotSpec` and the ``robot.toml`` schema (docs/interfaces.md).

A :class:`RobotSpec` says *what* to compile (the description file, xacro args, packages) and how the robot is
used (root body, feet, SMPL+H mapping table, mirror overrides, default pose).
:func:`gbc_mj.robot.compile.compile_robot` turns it into a :class:`~gbc_mj.robot.model.CompiledRobot`; the
registry (:mod:`gbc_mj.robot.registry`) finds specs by name or derives them for a bare description file.
"""

from __future__ import annotations

import json
import math
import os
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gbc_mj.errors import ConfigError
from gbc_mj.smpl_joints import body_joint_index

DESCRIPTION_SUFFIXES = (".urdf", ".xacro", ".xml")  # .urdf.xacro ends in .xacro
_TOP_KEYS = frozenset(
    {
        "name",
        "description",
        "root_body",
        "checkpoint",
        "xacro_args",
        "packages",
        "feet",
        "mapping",
        "mirror",
        "default_pose",
        "contact_exclusions",
    }
)


@dataclass(frozen=True)
class FootSpec:
    """One foot: ``name`` (-> site ``<name>_site``), its body, contact geoms (``()`` = derived), site [m]."""

    name: str
    body: str
    geoms: tuple[str, ...] = ()
    site_pos: tuple[float, float, float] | None = None  # body frame [m]; None = lowest point of the geoms


@dataclass(frozen=True)
class MappingEntry:
    """One row of the SMPL+H -> robot mapping table: human joint, robot body, point offset [m] in the body."""

    human: str
    robot: str
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    weight: float = 1.0


@dataclass(frozen=True)
class RobotSpec:
    """Everything needed to compile and use one robot (see module docstring)."""

    name: str
    source: Path
    root_body: str
    feet: tuple[FootSpec, ...] = ()
    mapping: tuple[MappingEntry, ...] = ()
    packages: dict[str, Path] = field(default_factory=dict)
    xacro_args: dict[str, str] = field(default_factory=dict)
    mirror_pairs: tuple[tuple[str, str], ...] = ()
    mirror_signs: dict[str, int] = field(default_factory=dict)
    default_pose: dict[str, float] = field(default_factory=dict)
    contact_exclusions: tuple[tuple[str, str], ...] = ()
    checkpoint: Path | None = None
    config_path: Path | None = None

    def to_json(self) -> dict[str, Any]:
        """A JSON-able view (used in the compile cache key and provenance)."""
        return {
            "name": self.name,
            "source": str(self.source),
            "root_body": self.root_body,
            "feet": [
                [f.name, f.body, list(f.geoms), None if f.site_pos is None else list(f.site_pos)]
                for f in self.feet
            ],
            "mapping": [[m.human, m.robot, list(m.offset), m.weight] for m in self.mapping],
            "packages": {k: str(v) for k, v in sorted(self.packages.items())},
            "xacro_args": dict(sorted(self.xacro_args.items())),
            "mirror_pairs": [list(p) for p in self.mirror_pairs],
            "mirror_signs": dict(sorted(self.mirror_signs.items())),
            "default_pose": dict(sorted(self.default_pose.items())),
            "contact_exclusions": [list(p) for p in self.contact_exclusions],
        }


# ----------------------------------------------------------------------------------------------- schema
def description_stem(path: Path) -> str:
    """``h1.urdf`` -> ``h1``; ``op3.urdf.xacro`` -> ``op3``."""
    n = path.name
    for suf in (".urdf.xacro", ".xacro", ".urdf", ".xml"):
        if n.endswith(suf):
            return n[: -len(suf)]
    return path.stem


def _err(path: Path | str, key: str, msg: str) -> ConfigError:
    return ConfigError(f"{path}: key '{key}': {msg}")


def _str(
    d: Mapping[str, Any], key: str, path: Path | str, *, required: bool = True, default: str = ""
) -> str:
    if key not in d:
        if required:
            raise _err(path, key, "is required (a string)")
        return default
    v = d[key]
    if not isinstance(v, str) or not v:
        raise _err(path, key, f"must be a non-empty string, got {v!r}")
    return v


def _vec3(v: Any, path: Path | str, key: str) -> tuple[float, float, float]:
    if (
        not isinstance(v, (list, tuple))
        or len(v) != 3
        or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
    ):
        raise _err(path, key, f"must be 3 finite numbers [m], got {v!r}")
    return (float(v[0]), float(v[1]), float(v[2]))


def _str_table(v: Any, path: Path | str, key: str) -> dict[str, str]:
    if not isinstance(v, dict):
        raise _err(path, key, f'must be a table of NAME = "value", got {type(v).__name__}')
    out = {}
    for k, x in v.items():
        if not isinstance(x, (str, int, float, bool)):
            raise _err(path, f"{key}.{k}", f"must be a string, got {x!r}")
        out[str(k)] = str(x).lower() if isinstance(x, bool) else str(x)
    return out


def _pairs(v: Any, path: Path | str, key: str) -> tuple[tuple[str, str], ...]:
    if not isinstance(v, list) or not all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(s, str) and s for s in p) for p in v
    ):
        raise _err(path, key, f'must be a list of ["a", "b"] name pairs, got {v!r}')
    return tuple((p[0], p[1]) for p in v)


def _table_array(v: Any, path: Path | str, key: str, valid: tuple[str, ...]) -> list[tuple[str, dict[str, Any]]]:
    """The entries of an array of tables ``[[key]]`` as (their key for messages, the table), unknown keys refused."""
    if not isinstance(v, list):
        raise _err(path, key, f"must be an array of tables [[{key}]]")
    out = []
    for i, t in enumerate(v):
        k = f"{key}[{i}]"
        if not isinstance(t, dict):
            raise _err(path, k, "must be a table")
        extra = set(t) - set(valid)
        if extra:
            raise _err(path, f"{k}.{sorted(extra)[0]}", f"unknown (valid: {', '.join(valid)})")
        out.append((k, t))
    return out


def _feet(v: Any, path: Path | str) -> tuple[FootSpec, ...]:
    feet = []
    for k, f in _table_array(v, path, "feet", ("name", "body", "geoms", "site_pos")):
        geoms = f.get("geoms", [])
        if not isinstance(geoms, list) or not all(isinstance(g, str) and g for g in geoms):
            raise _err(path, f"{k}.geoms", f"must be a list of geom names, got {geoms!r}")
        site = _vec3(f["site_pos"], path, f"{k}.site_pos") if "site_pos" in f else None
        feet.append(
            FootSpec(
                name=_str(f, "name", path), body=_str(f, "body", path), geoms=tuple(geoms), site_pos=site
            )
        )
    names = [f.name for f in feet]
    if len(set(names)) != len(names):
        raise _err(path, "feet", f"foot names must be unique, got {names}")
    return tuple(feet)


def _mapping(v: Any, path: Path | str) -> tuple[MappingEntry, ...]:
    out = []
    for k, m in _table_array(v, path, "mapping", ("human", "robot", "offset", "weight")):
        human = _str(m, "human", path)
        try:
            body_joint_index(human)
        except ConfigError as exc:
            raise _err(path, f"{k}.human", str(exc)) from None
        w = m.get("weight", 1.0)
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (math.isfinite(w) and w >= 0):
            raise _err(path, f"{k}.weight", f"must be a finite number >= 0, got {w!r}")
        off = _vec3(m["offset"], path, f"{k}.offset") if "offset" in m else (0.0, 0.0, 0.0)
        out.append(MappingEntry(human=human, robot=_str(m, "robot", path), offset=off, weight=float(w)))
    if out and body_joint_index(out[0].human) != 0:
        raise _err(path, "mapping[0].human", f"entry 0 must be the pelvis/root pair, got {out[0].human!r}")
    return tuple(out)


def _resolve_rel(base: Path, p: str) -> Path:
    q = Path(os.path.expanduser(p))
    return q if q.is_absolute() else (base / q).resolve()


def parse_robot_config(
    data: Mapping[str, Any],
    path: Path,
    *,
    source: Path | None = None,
    root_body: str | None = None,
    override_source: bool = False,
) -> RobotSpec:
    """Build a RobotSpec from a parsed robot.toml table (``source``/``root_body`` fill missing keys)."""
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise _err(path, unknown[0], f"unknown key (valid: {', '.join(sorted(_TOP_KEYS))})")
    base = path.parent
    if "description" in data and not (override_source and source is not None):
        src = _resolve_rel(base, _str(data, "description", path))
    elif source is not None:
        src = source
    else:
        raise _err(path, "description", "is required: the .urdf/.urdf.xacro/.xml file, relative to this file")
    if not src.name.endswith(DESCRIPTION_SUFFIXES):
        raise _err(path, "description", f"{src.name}: must end in .urdf, .urdf.xacro, .xacro or .xml")
    name = _str(data, "name", path, required=False) or description_stem(src)
    root = _str(data, "root_body", path, required=root_body is None, default=root_body or "")
    mirror = data.get("mirror", {})
    if not isinstance(mirror, dict) or set(mirror) - {"pairs", "signs"}:
        raise _err(path, "mirror", "must be a table with optional 'pairs' and 'signs'")
    signs_raw = mirror.get("signs", {})
    if not isinstance(signs_raw, dict) or not all(
        s in (-1, 1) and not isinstance(s, bool) for s in signs_raw.values()
    ):
        raise _err(path, "mirror.signs", f"must be a table joint = 1 or -1, got {signs_raw!r}")
    pose_raw = data.get("default_pose", {})
    excl_raw = data.get("contact_exclusions", [])
    if isinstance(pose_raw, dict) and "contact_exclusions" in pose_raw:
        # docs/interfaces.md's example writes this line after [default_pose], where TOML puts it inside.
        pose_raw = dict(pose_raw)
        excl_raw = list(excl_raw) + list(pose_raw.pop("contact_exclusions") or [])
    if not isinstance(pose_raw, dict) or not all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
        for x in pose_raw.values()
    ):
        raise _err(path, "default_pose", f"must be a table joint = angle [rad], got {pose_raw!r}")
    ckpt = data.get("checkpoint")
    if ckpt is not None and (not isinstance(ckpt, str) or not ckpt):
        raise _err(path, "checkpoint", f"must be a file name, got {ckpt!r}")
    feet = _feet(data.get("feet", []), path)
    mapping = _mapping(data.get("mapping", []), path)
    spec = RobotSpec(
        name=name,
        source=src,
        root_body=root,
        feet=feet,
        mapping=mapping,
        packages={
            k: _resolve_rel(base, v)
            for k, v in _str_table(data.get("packages", {}), path, "packages").items()
        },
        xacro_args=_str_table(data.get("xacro_args", {}), path, "xacro_args"),
        mirror_pairs=_pairs(mirror.get("pairs", []), path, "mirror.pairs"),
        mirror_signs={str(k): int(v) for k, v in signs_raw.items()},
        default_pose={str(k): float(v) for k, v in pose_raw.items()},
        contact_exclusions=_pairs(excl_raw, path, "contact_exclusions"),
        checkpoint=None if ckpt is None else _resolve_rel(base, ckpt),
        config_path=path,
    )
    if not spec.feet:  # grounding, contacts and the checks need feet: refuse here, not on every clip later
        raise _err(path, "feet", "no [[feet]] tables; at least one foot (name, body) is needed")
    return spec


def read_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: robot config not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


# ----------------------------------------------------------------------------------------------- derivation
_SIDE_TOKENS = {"left": "L", "l": "L", "right": "R", "r": "R"}


def name_tokens(name: str) -> list[str]:
    """Lower-case tokens of a joint/body name (split on ``_ - .`` and camelCase)."""
    parts = re.split(r"[_\-.\s]+", name)
    out: list[str] = []
    for part in parts:
        out.extend(t.lower() for t in re.findall(r"[A-Z]+(?=[A-Z][a-z]|\d|$)|[A-Z]?[a-z]+|[A-Z]+|\d+", part))
    return out


def side_of(name: str) -> str | None:
    """ "L", "R" or None (centre line) from a name's tokens."""
    for t in name_tokens(name):
        if t in _SIDE_TOKENS:
            return _SIDE_TOKENS[t]
    return None


LIMB_JOINTS = tuple(
    f"{s}_{j}" for s in ("L", "R") for j in ("Hip", "Knee", "Ankle", "Shoulder", "Elbow", "Wrist")
)


def unmapped_limbs(spec: RobotSpec) -> list[str]:
    """The :data:`LIMB_JOINTS` without a mapping row in ``spec`` (SMPL aliases count), in that order."""
    have = {body_joint_index(m.human) for m in spec.mapping}
    return [j for j in LIMB_JOINTS if body_joint_index(j) not in have]


def unmapped_message(missing: Sequence[str]) -> str:
    """One line for the limbs without mapping rows (they are not retargeted)."""
    return (
        f"no mapping row for {', '.join(missing)}: these limbs are not retargeted; add [[mapping]] rows "
        "(human = joint, robot = link) in a robot config (--config FILE)"
    )


def _toml_str(s: str) -> str:
    return json.dumps(s)  # a JSON string is a valid TOML basic string


def _toml_num(x: float) -> str:
    return repr(float(x))


def spec_to_toml(spec: RobotSpec, toml_dir: Path) -> str:
    """A robot.toml (the schema of docs/interfaces.md) for ``spec``, paths relative to ``toml_dir``.

    :func:`load_robot_config` of the text, written in ``toml_dir``, gives ``spec`` back (but ``config_path``).
    """

    def rel(p: Path) -> str:
        p = Path(p).resolve()
        try:
            return os.path.relpath(p, toml_dir.resolve())
        except ValueError:  # another drive (Windows)
            return str(p)

    out = [
        "# Robot config (schema: docs/interfaces.md); check it with `gbc-mj robot check THIS_FILE`.",
        f"name = {_toml_str(spec.name)}",
        f"description = {_toml_str(rel(spec.source))}",
        f"root_body = {_toml_str(spec.root_body)}",
    ]
    if spec.checkpoint is not None:
        out.append(f"checkpoint = {_toml_str(rel(spec.checkpoint))}")
    else:
        out.append(f"# checkpoint = {_toml_str(spec.name + '.pt')}  # the network `convert` uses by default")
    if spec.contact_exclusions:
        pairs = ", ".join(f"[{_toml_str(a)}, {_toml_str(b)}]" for a, b in spec.contact_exclusions)
        out.append(f"contact_exclusions = [{pairs}]")
    packages = {k: rel(v) for k, v in spec.packages.items()}
    for table, items in (("xacro_args", spec.xacro_args), ("packages", packages)):
        if items:
            out += ["", f"[{table}]"]
            out += [f"{_toml_str(k)} = {_toml_str(str(v))}" for k, v in sorted(items.items())]
    for f in spec.feet:
        out += ["", "[[feet]]", f"name = {_toml_str(f.name)}", f"body = {_toml_str(f.body)}",
                f"geoms = [{', '.join(_toml_str(g) for g in f.geoms)}]"]
        if f.site_pos is not None:
            out.append(f"site_pos = [{', '.join(_toml_num(x) for x in f.site_pos)}]")
    for m in spec.mapping:
        out += ["", "[[mapping]]", f"human = {_toml_str(m.human)}", f"robot = {_toml_str(m.robot)}",
                f"offset = [{', '.join(_toml_num(x) for x in m.offset)}]", f"weight = {_toml_num(m.weight)}"]
    if spec.mirror_pairs or spec.mirror_signs:
        out += ["", "[mirror]"]
        if spec.mirror_pairs:
            pairs = ", ".join(f"[{_toml_str(a)}, {_toml_str(b)}]" for a, b in spec.mirror_pairs)
            out.append(f"pairs = [{pairs}]")
        if spec.mirror_signs:
            signs = ", ".join(f"{_toml_str(k)} = {v}" for k, v in spec.mirror_signs.items())
            out.append(f"signs = {{ {signs} }}")
    out += ["", "[default_pose]  # joint = angle [rad]; joints not listed are 0"]
    out += [f"{_toml_str(k)} = {_toml_num(v)}" for k, v in spec.default_pose.items()]
    return "\n".join(out) + "\n"
