"""Compile a robot description (URDF / xacro / MJCF) into a replay-ready MuJoCo model, cached by content hash.

Flow (style.md convention 10): xacro -> URDF text -> :func:`gbc_mj.robot.urdf.prepare_urdf` (tree checks,
absolute mesh paths, visuals dropped unless asked, inertia repair, explicit ``<mujoco><compiler>`` block) ->
``MjSpec`` -> typed edits (free joint ``root`` on the root body, ``floor`` plane, ``<foot>_site`` per foot,
foot geom names, contact exclusions, joint ``actuatorfrcrange`` from URDF efforts, keyframe ``stand``) ->
compile -> checks (limits equal the URDF's; configured bodies and geoms exist) -> ``to_xml()`` artifact ->
reloaded from that file (so the returned model *is* the artifact).

``fusestatic``: fusing static links shrinks the model (H1 26 -> 21 bodies) but removes frames. We set
``fusestatic="true"`` only when no configured body (root, feet, mapping, exclusions) hangs off a fixed joint;
otherwise ``"false"`` so every URDF link stays a body. Either way every configured body is checked to exist.

Cache: ``$GBC_MJ_CACHE`` or ``~/.cache/gbc_mj/robots/<hash>/`` holds ``<name>.xml``, ``<name>.mjb`` and
``meta.json``; the hash covers the prepared description text, the spec, ``keep_visual``, the mesh files' sizes
and mtimes, this module's version and MuJoCo's version. A warm compile re-runs xacro and the URDF pass (to get
the hash) and loads the ``.mjb``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from gbc_mj.atomic import atomic_path, atomic_write_text
from gbc_mj.errors import CompileError, ConfigError
from gbc_mj.robot.model import (
    CompiledRobot,
    MirrorRules,
    _ro,
    derive_mirror,
    geom_floor_dist,
    is_collision_geom,
)
from gbc_mj.robot.spec import FootSpec, RobotSpec
from gbc_mj.robot.urdf import parse_urdf, parse_xml, prepare_urdf
from gbc_mj.robot.xacro import xacro_to_urdf
from gbc_mj.smpl_joints import body_joint_index

_LOG = logging.getLogger(__name__)

COMPILER_VERSION = "gbc_mj-compile-1"
FLOOR = "floor"
ROOT_JOINT = "root"
STAND_KEY = "stand"
STAND_TOL_M = 1e-3  # issue 2 "done when": lowest foot geometry on the floor within 1 mm
FOOT_LOWEST_BAND_M = 0.01  # derived foot geoms: within 1 cm of the foot's lowest collision point
_META = "meta.json"


def cache_root(cache_dir: str | os.PathLike[str] | None = None) -> Path:
    """The compile cache folder (argument, ``$GBC_MJ_CACHE``, or ``~/.cache/gbc_mj/robots``)."""
    if cache_dir is not None:
        return Path(cache_dir)
    env = os.environ.get("GBC_MJ_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "gbc_mj" / "robots"


def description_text(
    path: Path,
    packages: Mapping[str, Path],
    xacro_args: Mapping[str, str],
    cache_dir: str | os.PathLike[str] | None = None,
) -> str:
    """URDF text of a ``.urdf`` or xacro file (xacro output cached under ``<cache>/xacro`` when given)."""
    if path.name.endswith(".xacro"):
        xc = None if cache_dir is None else Path(cache_dir) / "xacro"
        return xacro_to_urdf(path, packages=packages, args=xacro_args, cache_dir=xc)
    try:
        return path.read_text()
    except OSError as exc:
        raise CompileError(f"{path}: cannot read robot description: {exc.strerror}") from None


def _mj_msg(exc: Exception) -> str:
    return " ".join(str(exc).split())


def _configured_bodies(spec: RobotSpec) -> set[str]:
    out = {spec.root_body} | {f.body for f in spec.feet} | {m.robot for m in spec.mapping}
    return out | {b for pair in spec.contact_exclusions for b in pair}


def _stat_key(files: list[Path]) -> list[list[Any]]:
    out = []
    for f in sorted(set(files)):
        st = f.stat()
        out.append([str(f), st.st_size, st.st_mtime_ns])
    return out


def _load_mjcf_spec(path: Path) -> tuple[mujoco.MjSpec, str, list[Path]]:
    try:
        text = path.read_text()
    except OSError as exc:
        raise CompileError(f"{path}: cannot read MJCF: {exc.strerror}") from None
    parse_xml(text, path)
    try:
        mjs = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:
        raise CompileError(f"{path}: MJCF does not load: {_mj_msg(exc)}") from None
    base = path.parent
    mdir = Path(mjs.meshdir) if mjs.meshdir else Path()
    mdir = mdir if mdir.is_absolute() else (base / mdir).resolve()
    mjs.meshdir = str(mdir)
    if mjs.texturedir:
        tdir = Path(mjs.texturedir)
        mjs.texturedir = str(tdir if tdir.is_absolute() else (base / tdir).resolve())
    files = []
    for mesh in mjs.meshes:
        if mesh.file:
            f = Path(mesh.file)
            f = f if f.is_absolute() else mdir / f
            if not f.is_file():
                raise CompileError(f"{path}: mesh '{mesh.name or mesh.file}' file {f} not found")
            files.append(f)
    return mjs, text, files


def compile_robot(
    spec: RobotSpec, *, keep_visual: bool = False, cache_dir: str | os.PathLike[str] | None = None
) -> CompiledRobot:
    """Compile ``spec`` (cached by content hash).

    Args:
        spec: the robot (see :mod:`gbc_mj.robot.registry`).
        keep_visual: keep visual geoms (their meshes must exist).
        cache_dir: cache folder (default ``$GBC_MJ_CACHE`` or ``~/.cache/gbc_mj/robots``).

    Returns:
        The compiled robot; ``mjcf_path`` is the cached MJCF artifact.

    Raises:
        CompileError: any bad input (one line naming the file and the element).
    """
    src = Path(spec.source)
    if not src.is_file():
        raise CompileError(f"{src}: robot description not found")
    urdf_info = None
    if src.name.endswith(".xml"):
        mjs, text, files = _load_mjcf_spec(src)
    else:
        raw = description_text(src, spec.packages, spec.xacro_args, cache_root(cache_dir))
        _, tree = parse_urdf(raw, src)
        fixed_children = {j.child for j in tree.joints if j.type == "fixed"}
        protect = sorted(_configured_bodies(spec) & fixed_children)
        if protect:
            _LOG.info("%s: fusestatic off to keep fixed-joint bodies %s", src, ", ".join(protect))
        urdf_info = prepare_urdf(raw, src, spec.packages, keep_visual=keep_visual, fusestatic=not protect)
        text, files = urdf_info.text, list(urdf_info.mesh_files)
        mjs = None
    key_doc = {
        "v": COMPILER_VERSION,
        "mujoco": mujoco.__version__,
        "text": text,
        "keep_visual": keep_visual,
        "spec": {k: v for k, v in spec.to_json().items()},
        "files": _stat_key(files),
    }
    digest = hashlib.sha256(json.dumps(key_doc, sort_keys=True).encode()).hexdigest()[:20]
    cdir = cache_root(cache_dir) / digest
    cached = _load_cached(spec, cdir, digest)
    if cached is not None:
        return cached
    if mjs is None:
        try:
            mjs = mujoco.MjSpec.from_string(text)
        except Exception as exc:
            raise CompileError(f"{src}: MuJoCo rejected the URDF: {_mj_msg(exc)}") from None
    meta = _build(spec, mjs, src, urdf_info, cdir=cdir, digest=digest)
    try:
        robot = _assemble(spec, _load_model(cdir, spec.name), meta, cdir / f"{spec.name}.xml", digest)
        atomic_write_text(
            cdir / _META, json.dumps(meta, indent=1)
        )  # last: its presence marks a complete entry
    except BaseException:
        shutil.rmtree(cdir, ignore_errors=True)
        raise
    return robot


def _children(body: mujoco.MjsBody) -> list[mujoco.MjsBody]:
    out, c = [], body.first_body()
    while c is not None:
        out.append(c)
        c = body.next_body(c)
    return out


def _edit_spec(spec: RobotSpec, mjs: mujoco.MjSpec, src: Path, urdf_info: Any) -> None:
    """Free joint, floor, foot sites and geom names, exclusions and joint force ranges, in place."""
    _add_free_joint(spec, mjs, src)
    if mjs.geom(FLOOR) is None:
        mjs.worldbody.add_geom(name=FLOOR, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05])
    for foot in spec.feet:
        _edit_foot(mjs, foot, src)
    for m in spec.mapping:
        if mjs.body(m.robot) is None:
            raise CompileError(f"{src}: mapping '{m.human}' names body '{m.robot}' that does not exist")
    for a, b in spec.contact_exclusions:
        for n in (a, b):
            if mjs.body(n) is None:
                raise CompileError(f"{src}: contact_exclusions names body '{n}' that does not exist")
        mjs.add_exclude(bodyname1=a, bodyname2=b)
    if urdf_info is not None:
        for j in urdf_info.tree.joints:
            sj = mjs.joint(j.name)
            if sj is not None and np.isfinite(j.effort) and j.effort > 0:
                sj.actfrcrange = [-j.effort, j.effort]
                sj.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE


def _add_free_joint(spec: RobotSpec, mjs: mujoco.MjSpec, src: Path) -> None:
    """The root body's free joint (named ROOT_JOINT): its own one renamed, else one added (the fixed-base
    model's keyframes dropped); the root must be a top-level body without other joints."""
    tops = _children(mjs.worldbody)
    names = [b.name for b in tops]
    root = mjs.body(spec.root_body) if spec.root_body else None
    if root is None or root.name not in names:
        where = "is not a body" if root is None else "is not the root of the tree"
        raise CompileError(
            f"{src}: root_body '{spec.root_body}' {where} (top-level bodies: {', '.join(names)})"
        )
    joints = list(root.joints)
    free = [j for j in joints if j.type == mujoco.mjtJoint.mjJNT_FREE]
    if free and len(joints) == 1:
        free[0].name = ROOT_JOINT
    elif joints:
        raise CompileError(
            f"{src}: root body '{root.name}' already has joints "
            f"{', '.join(j.name for j in joints)}; it needs none (a free joint is added)"
        )
    else:
        root.add_freejoint(name=ROOT_JOINT)
        for key in list(mjs.keys):  # keyframes of the fixed-base model no longer match nq
            _LOG.warning("%s: keyframe '%s' dropped (the model gained a free joint)", src, key.name)
            mjs.delete(key)


def _edit_foot(mjs: mujoco.MjSpec, foot: FootSpec, src: Path) -> None:
    """A foot's unnamed colliding geoms named, its configured geoms checked, its site added or placed."""
    body = mjs.body(foot.body)
    if body is None:
        raise CompileError(f"{src}: foot '{foot.name}' body '{foot.body}' does not exist")
    for k, g in enumerate(body.geoms):
        if not g.name and (g.contype or g.conaffinity):
            g.name = f"{foot.name}_geom{k}"
    for gname in foot.geoms:
        if mjs.geom(gname) is None:
            have = ", ".join(g.name for g in body.geoms if g.name) or "none named"
            raise CompileError(
                f"{src}: foot '{foot.name}' geom '{gname}' does not exist "
                f"(geoms of body '{foot.body}': {have})"
            )
    site = mjs.site(f"{foot.name}_site")
    if site is None:
        site = body.add_site(name=f"{foot.name}_site", size=[0.01, 0.01, 0.01], group=3)
    elif site.parent.name != foot.body:
        raise CompileError(
            f"{src}: site '{site.name}' exists on body '{site.parent.name}', not on foot "
            f"body '{foot.body}'"
        )
    if foot.site_pos is not None or not np.any(site.pos):
        site.pos = list(foot.site_pos or (0.0, 0.0, 0.0))


def _dofs(model: mujoco.MjModel, src: Path) -> list[int]:
    ids = []
    for j in range(model.njnt):
        jt = model.jnt_type[j]
        if jt == mujoco.mjtJoint.mjJNT_FREE:
            continue
        if jt == mujoco.mjtJoint.mjJNT_BALL:
            raise CompileError(
                f"{src}: joint '{model.joint(j).name}' is a ball/spherical joint; only hinge and "
                "slide joints (revolute/continuous/prismatic) can be actions"
            )
        ids.append(j)
    return ids


def _default_pose(spec: RobotSpec, model: mujoco.MjModel, jids: list[int], src: Path) -> np.ndarray:
    names = [model.joint(j).name for j in jids]
    q = np.array([model.qpos0[model.jnt_qposadr[j]] for j in jids], dtype=np.float64)
    for n, v in spec.default_pose.items():
        if n not in names:
            raise CompileError(
                f"{src}: default_pose names joint '{n}' that does not exist (joints: {', '.join(names)})"
            )
        i = names.index(n)
        j = jids[i]
        if model.jnt_limited[j] and not (model.jnt_range[j, 0] - 1e-9 <= v <= model.jnt_range[j, 1] + 1e-9):
            raise CompileError(
                f"{src}: default_pose {n} = {v} outside its range {model.jnt_range[j].tolist()}"
            )
        q[i] = v
    return q


def _pose_data(
    model: mujoco.MjModel, root_jnt: int, jids: list[int], jpos: np.ndarray, z: float
) -> mujoco.MjData:
    d = mujoco.MjData(model)
    d.qpos[:] = model.qpos0
    a = model.jnt_qposadr[root_jnt]
    d.qpos[a : a + 7] = [0.0, 0.0, z, 1.0, 0.0, 0.0, 0.0]
    d.qpos[model.jnt_qposadr[jids]] = jpos
    mujoco.mj_kinematics(model, d)
    return d


def _foot_geoms(
    spec: RobotSpec, model: mujoco.MjModel, d: mujoco.MjData, floor: int, src: Path
) -> list[list[str]]:
    out = []
    for foot in spec.feet:
        if foot.geoms:
            out.append(list(foot.geoms))
            continue
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, foot.body)
        gids = [g for g in range(model.ngeom) if model.geom_bodyid[g] == bid and is_collision_geom(model, g)]
        if not gids:
            raise CompileError(
                f"{src}: foot '{foot.name}' body '{foot.body}' has no collision geoms; "
                "list geoms = [...] in the config"
            )
        dist = geom_floor_dist(model, d, floor, gids)
        out.append(
            [
                model.geom(g).name
                for g, z in zip(gids, dist, strict=True)
                if z <= dist.min() + FOOT_LOWEST_BAND_M
            ]
        )
    return out


def _place_foot_sites(spec: RobotSpec, mjs: mujoco.MjSpec, model: mujoco.MjModel, d: mujoco.MjData, *, floor: int,
                      foot_geoms: list[list[str]]) -> None:
    """Sites without a configured position: centroid of the foot geoms in x-y, at their lowest point."""
    for foot, gnames in zip(spec.feet, foot_geoms, strict=True):
        if foot.site_pos is not None or np.any(mjs.site(f"{foot.name}_site").pos):
            continue
        gids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in gnames]
        dist = geom_floor_dist(model, d, floor, gids)
        p_w = np.append(d.geom_xpos[gids, :2].mean(axis=0), dist.min())
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, foot.body)
        p_b = d.xmat[bid].reshape(3, 3).T @ (p_w - d.xpos[bid])
        mjs.site(f"{foot.name}_site").pos = p_b.tolist()


def _dof_limits(model: mujoco.MjModel, jids: list[int], urdf_info: Any) -> tuple[np.ndarray, np.ndarray]:
    """(velocity, effort) limit per dof, NaN where none is known: the URDF's (positive, finite), else the
    MJCF's actuator force range (effort only)."""
    effort = np.full(len(jids), np.nan)
    velocity = np.full(len(jids), np.nan)
    by_name = {j.name: j for j in urdf_info.tree.joints} if urdf_info is not None else {}
    for i, j in enumerate(jids):
        uj = by_name.get(model.joint(j).name)
        if uj is not None:
            velocity[i] = uj.velocity if np.isfinite(uj.velocity) and uj.velocity > 0 else np.nan
            effort[i] = uj.effort if np.isfinite(uj.effort) and uj.effort > 0 else np.nan
        elif model.jnt_actfrclimited[j]:
            effort[i] = float(np.abs(model.jnt_actfrcrange[j]).max())
    return velocity, effort


def _build(
    spec: RobotSpec, mjs: mujoco.MjSpec, src: Path, urdf_info: Any, *, cdir: Path, digest: str
) -> dict[str, Any]:
    """Edit, compile, derive standing pose / foot geoms / sites, write XML + mjb; return the metadata.

    The caller writes ``meta.json`` once the reloaded artifact assembled (it marks a complete entry).
    """
    _edit_spec(spec, mjs, src, urdf_info)
    try:
        model = mjs.compile()
    except Exception as exc:
        raise CompileError(f"{src}: MuJoCo compile failed: {_mj_msg(exc)}") from None
    missing = sorted(
        b for b in _configured_bodies(spec) if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) < 0
    )
    if missing:
        raise CompileError(f"{src}: bodies {', '.join(missing)} vanished in compilation (fused static links)")
    jids = _dofs(model, src)
    if urdf_info is not None:
        _check_limits(model, urdf_info, src)
    root_jnt = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, ROOT_JOINT)
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, FLOOR)
    jpos = _default_pose(spec, model, jids, src)
    d = _pose_data(model, root_jnt, jids, jpos, 0.0)
    foot_geoms = _foot_geoms(spec, model, d, floor, src)
    _place_foot_sites(spec, mjs, model, d, floor=floor, foot_geoms=foot_geoms)
    all_feet = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for gs in foot_geoms for g in gs]
    height = (
        -float(geom_floor_dist(model, d, floor, all_feet).min())
        if all_feet
        else float(model.body_pos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, spec.root_body)][2])
    )
    qpos = np.array(d.qpos)
    qpos[model.jnt_qposadr[root_jnt] + 2] = height
    key = mjs.key(STAND_KEY)
    if key is None:
        mjs.add_key(name=STAND_KEY, qpos=qpos.tolist())
    else:
        key.qpos = qpos.tolist()
    try:
        xml = mjs.to_xml()
    except Exception as exc:
        raise CompileError(f"{src}: MJCF export failed: {_mj_msg(exc)}") from None
    velocity, effort = _dof_limits(model, jids, urdf_info)
    meta = {
        "version": COMPILER_VERSION,
        "hash": digest,
        "name": spec.name,
        "source": str(src),
        "dof_names": [model.joint(j).name for j in jids],
        "velocity_limits": _nan_list(velocity),
        "effort_limits": _nan_list(effort),
        "foot_geoms": foot_geoms,
        "default_joint_pos": jpos.tolist(),
        "repaired_links": list(urdf_info.repaired_links) if urdf_info is not None else [],
    }
    cdir.mkdir(parents=True, exist_ok=True)
    xml_path = cdir / f"{spec.name}.xml"
    atomic_write_text(xml_path, xml)
    try:
        final = mujoco.MjModel.from_xml_path(str(xml_path))
    except Exception as exc:
        xml_path.unlink(missing_ok=True)
        raise CompileError(f"{src}: written MJCF {xml_path} does not reload: {_mj_msg(exc)}") from None
    with atomic_path(cdir / f"{spec.name}.mjb") as tmp:
        mujoco.mj_saveModel(final, str(tmp), None)
    return meta


def _nan_list(a: np.ndarray) -> list[float | None]:
    return [float(v) if np.isfinite(v) else None for v in a]


def _check_limits(model: mujoco.MjModel, urdf_info: Any, src: Path) -> None:
    for uj in urdf_info.tree.joints:
        if not uj.has_limit:
            continue
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, uj.name)
        if jid < 0:
            continue
        rng = model.jnt_range[jid]
        if not model.jnt_limited[jid] or not np.allclose(rng, [uj.lower, uj.upper], atol=1e-9):
            raise CompileError(
                f"{src}: joint '{uj.name}' compiled range {rng.tolist()} differs from the URDF "
                f"<limit lower={uj.lower} upper={uj.upper}>"
            )


def _load_model(cdir: Path, name: str) -> mujoco.MjModel:
    mjb = cdir / f"{name}.mjb"
    if mjb.is_file():
        return mujoco.MjModel.from_binary_path(str(mjb))
    return mujoco.MjModel.from_xml_path(str(cdir / f"{name}.xml"))


def _load_cached(spec: RobotSpec, cdir: Path, digest: str) -> CompiledRobot | None:
    meta_path = cdir / _META
    if not meta_path.is_file() or not (cdir / f"{spec.name}.xml").is_file():
        return None
    try:
        meta = json.loads(meta_path.read_text())
        model = _load_model(cdir, spec.name)
        if meta.get("hash") != digest:
            return None
        return _assemble(spec, model, meta, cdir / f"{spec.name}.xml", digest)
    except (OSError, ValueError, KeyError, CompileError) as exc:  # a damaged entry: rebuild it
        _LOG.warning("compile cache %s unusable (%s); rebuilding", cdir, exc)
        return None


def _assemble(
    spec: RobotSpec, model: mujoco.MjModel, meta: dict[str, Any], mjcf_path: Path, digest: str
) -> CompiledRobot:
    src = spec.source

    def oid(kind: mujoco.mjtObj, name: str) -> int:
        i = mujoco.mj_name2id(model, kind, name)
        if i < 0:
            raise CompileError(f"{src}: compiled model has no {kind.name[6:].lower()} '{name}'")
        return i

    dof_names = tuple(meta["dof_names"])
    jids = np.array([oid(mujoco.mjtObj.mjOBJ_JOINT, n) for n in dof_names], dtype=np.int64)
    root_jnt = oid(mujoco.mjtObj.mjOBJ_JOINT, ROOT_JOINT)
    floor = oid(mujoco.mjtObj.mjOBJ_GEOM, FLOOR)
    limits = np.array(model.jnt_range[jids], dtype=np.float64)
    for i, j in enumerate(jids):
        if not model.jnt_limited[j]:
            limits[i] = (
                (-np.pi, np.pi) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE else (-np.inf, np.inf)
            )
    foot_geom_ids = tuple(tuple(oid(mujoco.mjtObj.mjOBJ_GEOM, g) for g in gs) for gs in meta["foot_geoms"])
    jpos = np.array(meta["default_joint_pos"], dtype=np.float64)
    d = _pose_data(model, root_jnt, list(jids), jpos, 0.0)
    all_feet = [g for gs in foot_geom_ids for g in gs]
    root_body = oid(mujoco.mjtObj.mjOBJ_BODY, spec.root_body)
    height = -float(geom_floor_dist(model, d, floor, all_feet).min()) if all_feet else 0.0
    default_qpos = np.array(d.qpos)
    default_qpos[model.jnt_qposadr[root_jnt] + 2] = height
    mirror: MirrorRules = derive_mirror(
        model,
        list(jids),
        dof_names,
        [f.name for f in spec.feet],
        pair_overrides=spec.mirror_pairs,
        sign_overrides=spec.mirror_signs,
        where=str(src),
    )
    try:
        human_idx = [body_joint_index(m.human) for m in spec.mapping]
    except ConfigError as exc:
        raise CompileError(f"{spec.config_path or src}: {exc}") from None
    return CompiledRobot(
        spec=spec,
        name=spec.name,
        model=model,
        mjcf_path=mjcf_path,
        model_hash=digest,
        dof_names=dof_names,
        qpos_adr=_ro(model.jnt_qposadr[jids], np.int64),
        dof_adr=_ro(model.jnt_dofadr[jids], np.int64),
        joint_limits=_ro(limits),
        velocity_limits=_ro([np.nan if v is None else v for v in meta["velocity_limits"]]),
        effort_limits=_ro([np.nan if v is None else v for v in meta["effort_limits"]]),
        foot_names=tuple(f.name for f in spec.feet),
        foot_site_ids=_ro([oid(mujoco.mjtObj.mjOBJ_SITE, f"{f.name}_site") for f in spec.feet], np.int64),
        foot_geom_ids=foot_geom_ids,
        floor_geom_id=floor,
        root_body_id=root_body,
        root_joint_id=root_jnt,
        mass_kg=float(model.body_subtreemass[root_body]),
        standing_root_height_m=height,
        default_joint_pos=_ro(jpos),
        default_qpos=_ro(default_qpos),
        mirror=mirror,
        mapping_body_ids=_ro([oid(mujoco.mjtObj.mjOBJ_BODY, m.robot) for m in spec.mapping], np.int64),
        mapping_offsets=_ro(np.array([m.offset for m in spec.mapping], dtype=np.float64).reshape(-1, 3)),
        mapping_weights=_ro([m.weight for m in spec.mapping]),
        mapping_human_idx=_ro(human_idx, np.int64),
        joint_ids=_ro(jids, np.int64),
    )


def write_mjcf(robot: CompiledRobot, out_dir: str | os.PathLike[str]) -> Path:
    """Copy the robot's MJCF artifact to ``out_dir/<name>.xml`` (atomic); it loads on its own."""
    out = Path(out_dir) / f"{robot.name}.xml"
    atomic_write_text(out, Path(robot.mjcf_path).read_text())
    return out


__all__ = [
    "CompiledRobot",
    "MirrorRules",
    "cache_root",
    "compile_robot",
    "description_text",
    "write_mjcf",
    "COMPILER_VERSION",
]
