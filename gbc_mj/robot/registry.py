"""Robot registry: built-in and ``$GBC_MJ_MODELS`` robots by name, description files, derived configs.

The spec and the ``robot.toml`` schema are :mod:`gbc_mj.robot.spec`.

Registered robots live in ``models/`` next to the package (the repository's) and in the folders of
``$GBC_MJ_MODELS``, which add to the built-in ones (:func:`models_dirs`).

Configs for a bare description file (no ``--config``) are derived by :func:`derive_spec`:
- root body: the root link of the URDF tree (a leading ``world`` link is skipped) / the first MJCF body;
- feet and mapping: from the kinematic tree, the zero-pose geometry and the link names
  (:mod:`gbc_mj.robot.derive`); feet get ``geoms = []`` (at compile time: that body's collision geoms whose
  lowest point is within 1 cm of the body's lowest collision point at the default pose) and the site at their
  lowest point. Limbs left without a mapping row are logged as a warning (:func:`unmapped_limbs`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import mujoco

from gbc_mj.errors import CompileError, ConfigError, UnknownRobot
from gbc_mj.robot.compile import compile_robot, description_text
from gbc_mj.robot.derive import guess_by_names, guess_config
from gbc_mj.robot.spec import (
    DESCRIPTION_SUFFIXES,
    RobotSpec,
    description_stem,
    parse_robot_config,
    read_toml,
    unmapped_limbs,
    unmapped_message,
)
from gbc_mj.robot.urdf import parse_urdf, strip_world_link

_LOG = logging.getLogger(__name__)

DEFAULT_ROBOT = "g1"


def load_robot_config(
    path: str | os.PathLike[str], *, source: Path | None = None, override_source: bool = False
) -> RobotSpec:
    """Read a robot.toml (the schema of docs/interfaces.md).

    Args:
        path: the TOML file.
        source: the description file to use when the config has no ``description`` key.
        override_source: use ``source`` even when the config names a description.

    Raises:
        ConfigError: unreadable TOML or any invalid key (the message names the file and the key).
    """

    p = Path(path).resolve()
    data = read_toml(p)
    if "root_body" in data or ("description" not in data and source is None):
        return parse_robot_config(data, p, source=source, override_source=override_source)
    spec = parse_robot_config(data, p, source=source, root_body="", override_source=override_source)
    # No root_body: the root of the description's tree (derived with the config's own packages/args).
    root, _ = _bodies_of(spec.source, spec.packages, spec.xacro_args)
    return replace(spec, root_body=root)


def models_dir() -> Path:
    """The built-in models folder: ``models/`` next to the package."""
    return Path(__file__).resolve().parents[2] / "models"


def models_dirs() -> tuple[Path, ...]:
    """The robot folders searched, in order: each folder of ``$GBC_MJ_MODELS`` (``os.pathsep``-separated),
    then the built-in :func:`models_dir`. They add to each other; on a name in several, the first wins."""
    env = [Path(p).expanduser().resolve() for p in os.environ.get("GBC_MJ_MODELS", "").split(os.pathsep) if p]
    out: list[Path] = []
    for d in (*env, models_dir()):
        if d not in out:
            out.append(d)
    return tuple(out)


def _robot_toml(name: str) -> Path | None:
    for d in models_dirs():
        p = d / name / "robot.toml"
        if p.is_file():
            return p
    return None


def list_robots() -> tuple[str, ...]:
    """Names of the registered robots (folders of the models dirs holding a robot.toml), sorted."""
    names = {p.parent.name for d in models_dirs() if d.is_dir() for p in d.glob("*/robot.toml")}
    return tuple(sorted(names))


def get_robot(name: str) -> RobotSpec:
    """The registered robot ``name`` (built-in, or in a ``$GBC_MJ_MODELS`` folder).

    Raises:
        UnknownRobot: no such robot (the message lists the available ones).
    """
    path = _robot_toml(name) if name and os.sep not in name and name not in (".", "..") else None
    if path is None:
        avail = ", ".join(list_robots()) or "none"
        where = ", ".join(str(d) for d in models_dirs())
        raise UnknownRobot(f"unknown robot {name!r}; available: {avail} (in {where})")
    return load_robot_config(path)


def resolve_robot(
    src: str | os.PathLike[str] | None = None,
    *,
    packages: Mapping[str, Any] | None = None,
    xacro_args: Mapping[str, str] | None = None,
    config: str | os.PathLike[str] | None = None,
) -> RobotSpec:
    """A RobotSpec from a built-in name or a description path, plus optional config/packages/args.

    Args:
        src: registered robot name, a path to ``.urdf`` / ``.urdf.xacro`` / ``.xacro`` / ``.xml``, or a robot
            config ``.toml`` (its ``description`` names the file); None = the config's description, or the
            default robot.
        packages: extra package -> folder entries (override the config's).
        xacro_args: extra xacro args (override the config's).
        config: a robot.toml; without it, a built-in's own config, or one derived from the file
            (see module docstring).

    Raises:
        UnknownRobot: ``src`` is neither a file nor a built-in name. ConfigError: a bad config.
    """

    pk = {str(k): Path(v).resolve() for k, v in (packages or {}).items()}
    xa = {str(k): str(v) for k, v in (xacro_args or {}).items()}
    spec: RobotSpec
    s = None if src is None else str(src)
    is_path = s is not None and (s.endswith(DESCRIPTION_SUFFIXES) or os.sep in s or Path(s).is_file())
    if s is not None and s.endswith(".toml"):
        # A robot TOML: its description names the file (relative to the TOML's folder).
        if config is not None:
            raise ConfigError(f"{s}: --robot is a robot config already; drop --config {config}")
        p = Path(s).expanduser().resolve()
        if not p.is_file():
            raise UnknownRobot(f"{p}: robot config not found")
        spec = load_robot_config(p)
    elif s is not None and is_path:
        p = Path(s).expanduser().resolve()
        if not p.is_file():
            raise UnknownRobot(
                f"{p}: robot description not found (a .urdf/.urdf.xacro/.xacro/.xml/.toml path or one "
                f"of: {', '.join(list_robots()) or 'none'})"
            )
        if not p.name.endswith(DESCRIPTION_SUFFIXES):
            raise UnknownRobot(
                f"{p}: not a robot description (.urdf, .urdf.xacro, .xacro or .xml) or robot config (.toml)"
            )
        if config is not None:
            spec = load_robot_config(config, source=p, override_source=True)
        else:
            spec = derive_spec(p, packages=pk, xacro_args=xa)
    elif config is not None:
        spec = load_robot_config(config, source=get_robot(s).source if s else None)
    else:
        spec = get_robot(s or DEFAULT_ROBOT)
    if pk or xa:
        spec = replace(spec, packages={**spec.packages, **pk}, xacro_args={**spec.xacro_args, **xa})
    return spec


def _bodies_of(
    path: Path, packages: Mapping[str, Path], xacro_args: Mapping[str, str]
) -> tuple[str, list[tuple[str, bool]]]:
    """(root body, [(body, attached by a moving joint)] depth-first) of a description file."""
    if path.name.endswith(".xml"):
        try:
            spec = mujoco.MjSpec.from_file(str(path))
        except Exception as exc:
            raise CompileError(f"{path}: MJCF does not load: {' '.join(str(exc).split())}") from None
        first = spec.worldbody.first_body()
        if first is None:
            raise CompileError(f"{path}: MJCF has no body under <worldbody>")
        out: list[tuple[str, bool]] = []
        stack = [first]
        while stack:
            b = stack.pop()
            out.append((b.name, len(list(b.joints)) > 0))
            kids = []
            c = b.first_body()
            while c is not None:
                kids.append(c)
                c = b.next_body(c)
            stack.extend(reversed(kids))
        return first.name, out
    text = description_text(path, packages, xacro_args)
    root_el, tree = parse_urdf(text, path)
    tree = strip_world_link(root_el, tree, path)
    pj = tree.parent_joint()
    return tree.root, [(lk, lk in pj and pj[lk].type != "fixed") for lk in tree.depth_first()]


def derive_spec(
    path: Path, *, packages: Mapping[str, Path] | None = None, xacro_args: Mapping[str, str] | None = None
) -> RobotSpec:
    """A RobotSpec for a bare description file: root, feet and mapping guessed (:mod:`gbc_mj.robot.derive`).

    A description that does not compile (yet) gets a guess from its link names alone. Logs a warning naming
    every limb joint that got no mapping row (see :func:`unmapped_limbs`).
    """
    root, bodies = _bodies_of(path, packages or {}, xacro_args or {})
    probe = RobotSpec(
        name=description_stem(path),
        source=path,
        root_body=root,
        packages=dict(packages or {}),
        xacro_args=dict(xacro_args or {}),
    )
    try:
        feet, mapping = guess_config(compile_robot(probe))
    except CompileError as exc:  # e.g. a mesh not found yet: names only; compiling the spec says why
        _LOG.debug("%s: guessing the config from names only (%s)", path, exc)
        feet, mapping = guess_by_names(root, bodies)
    spec = replace(probe, feet=feet, mapping=mapping)
    _LOG.info(
        "%s: derived config: root %s, feet %s, %d mapping rows",
        path,
        root,
        [f.body for f in feet],
        len(mapping),
    )
    missing = unmapped_limbs(spec)
    if missing:
        _LOG.warning("%s: %s", path, unmapped_message(missing))
    return spec


# The limb joints every robot should map (a humanoid's hips, knees, ankles, shoulders, elbows, wrists).
