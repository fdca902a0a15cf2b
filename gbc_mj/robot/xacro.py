"""xacro -> URDF text without a ROS install.

xacro 2.x resolves ``$(find pkg)`` through ``ament_index_python``, which is not installed (environment.md §5).
We use option 3 of that section, a substitution pre-pass: the text files of every mapped package (and of the
entry file's folder) are copied into a temporary mirror with ``$(find pkg)`` replaced by the package's mirror
folder, so includes read substituted copies; xacro runs unchanged on the mirrored entry file; finally the
mirror folders in the output are mapped back to the real package folders, so ``$(find pkg)/meshes/x.stl`` ends
up as an absolute path to the real mesh. ``package://`` URIs pass through untouched (the compiler resolves
them).

Packages are taken from the ``packages`` map; a package that contains the entry file (a ``package.xml`` above
it) is added automatically, so a package's own ``$(find self)`` includes work with no map at all.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import os
import re
import shutil
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

from gbc_mj.atomic import atomic_write_text
from gbc_mj.errors import CompileError

_LOG = logging.getLogger(__name__)

_FIND = re.compile(r"\$\(\s*find\s+([^\s)]+)\s*\)")
# Files xacro may read (includes, yaml properties); meshes and images are never copied.
_TEXT_SUFFIXES = frozenset(
    {".xacro", ".urdf", ".xml", ".yaml", ".yml", ".gazebo", ".trans", ".sdf", ".macro"}
)
_MAX_FILES = 5000  # a package folder this large is almost certainly mis-mapped (e.g. a home directory)


def own_package(path: Path) -> tuple[str, Path] | None:
    """The ROS package containing ``path`` (nearest package.xml above it), as (name, folder)."""
    for d in path.parents:
        px = d / "package.xml"
        if px.is_file():
            try:
                name = (ET.parse(px).getroot().findtext("name") or "").strip()
            except ET.ParseError:
                return None
            return (name, d) if name else None
    return None


def _text_files(root: Path) -> list[Path]:
    out: list[Path] = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = [d for d in dirnames if not d.startswith(".")]
        for f in filenames:
            if Path(f).suffix.lower() in _TEXT_SUFFIXES:
                out.append(Path(dirpath) / f)
                if len(out) > _MAX_FILES:
                    raise CompileError(
                        f"{root}: more than {_MAX_FILES} description files; is the package "
                        "folder mapped correctly?"
                    )
    return out


def xacro_to_urdf(
    path: str | os.PathLike[str],
    *,
    packages: Mapping[str, str | os.PathLike[str]] | None = None,
    args: Mapping[str, str] | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
) -> str:
    """Expand a xacro file to URDF text.

    Args:
        path: the ``.xacro`` / ``.urdf.xacro`` entry file.
        packages: package name -> folder for ``$(find NAME)``.
        args: xacro arguments (``$(arg K)``).
        cache_dir: optional folder for expanded results; an entry is reused while the entry file and every
            file xacro read (``xacro.all_includes``) keep their size and mtime.

    Returns:
        URDF XML text; ``$(find pkg)`` paths point into the real package folders.

    Raises:
        CompileError: missing file, an undefined xacro arg, a ``$(find)`` of an unmapped package, or any
            other xacro failure (one line naming the file).
    """
    p = Path(path).resolve()
    if not p.is_file():
        raise CompileError(f"{p}: xacro file not found")
    pk = {str(k): Path(v).resolve() for k, v in (packages or {}).items()}
    own = own_package(p)
    if own is not None and own[0] not in pk:
        pk[own[0]] = own[1]
    st = p.stat()
    key = (
        str(p),
        st.st_mtime_ns,
        st.st_size,
        tuple(sorted((k, str(v)) for k, v in pk.items())),
        tuple(sorted((args or {}).items())),
    )
    if cache_dir is None:
        return _expanded(key)[0]
    entry = Path(cache_dir) / (hashlib.sha256(json.dumps(key).encode()).hexdigest()[:24] + ".json")
    try:
        doc = json.loads(entry.read_text())
        if doc["deps"] == _stats(doc["deps"]):
            return str(doc["text"])
    except (OSError, ValueError, KeyError, TypeError):
        pass
    text, deps = _expanded(key)
    try:
        atomic_write_text(entry, json.dumps({"deps": _stats([d[0] for d in deps]), "text": text}))
    except OSError as exc:  # a read-only cache is not an error
        _LOG.debug("xacro cache not written: %s", exc)
    return text


def _stats(deps: list) -> list[list[object]]:  # type: ignore[type-arg]
    out: list[list[object]] = []
    for d in deps:
        f = d[0] if isinstance(d, list) else d
        try:
            st = os.stat(f)
            out.append([f, st.st_size, st.st_mtime_ns])
        except OSError:
            out.append([f, -1, -1])
    return out


def _expanded(key: tuple) -> tuple[str, tuple[list[object], ...]]:  # type: ignore[type-arg]
    """In-process memo of :func:`_expand`, invalidated when any file xacro read changed."""
    hit = _expand_cached(key)
    if list(hit[1]) != _stats([d[0] for d in hit[1]]):
        _expand_cached.cache_clear()
        hit = _expand_cached(key)
    return hit


@functools.lru_cache(maxsize=32)
def _expand_cached(key: tuple) -> tuple[str, tuple[list[object], ...]]:  # type: ignore[type-arg]
    path_s, _, _, pk_items, arg_items = key
    text, deps = _expand(Path(path_s), {k: Path(v) for k, v in pk_items}, dict(arg_items))
    return text, tuple(_stats([path_s, *deps]))


def _expand(p: Path, pk: dict[str, Path], args: dict[str, str]) -> tuple[str, list[str]]:
    import xacro  # noqa: PLC0415  (import cost only when a xacro file is used)

    roots = list(dict.fromkeys(pk.values()))
    if not any(p.is_relative_to(r) for r in roots):
        roots.append(p.parent)
    files = {r: _text_files(r) for r in roots}
    uses_find = any(_FIND.search(f.read_text(errors="replace")) for fs in files.values() for f in fs) or bool(
        _FIND.search(p.read_text(errors="replace"))
    )
    if not uses_find:
        return _run_xacro(xacro, p, p, args, back={}, pk=pk)
    with tempfile.TemporaryDirectory(prefix="gbc_mj_xacro_") as tmp:
        mirror = {r: Path(tmp) / f"r{i}" for i, r in enumerate(roots)}
        sub = {name: mirror[d] for name, d in pk.items()}

        def repl(m: re.Match[str]) -> str:
            target = sub.get(m.group(1))
            return str(target) if target is not None else m.group(0)

        for r, fs in files.items():
            for f in fs:
                dst = mirror[r] / f.relative_to(r)
                dst.parent.mkdir(parents=True, exist_ok=True)
                dst.write_text(_FIND.sub(repl, f.read_text(errors="replace")))
        # Non-text files next to the entry (rare: xacro.load_yaml of an odd suffix) stay reachable by copying
        # nothing more; an include that misses them fails with xacro's own message below.
        root_of = next(r for r in roots if p.is_relative_to(r))
        entry = mirror[root_of] / p.relative_to(root_of)
        if not entry.is_file():  # entry with an unusual suffix: copy it too
            entry.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(p, entry)
            entry.write_text(_FIND.sub(repl, p.read_text(errors="replace")))
        back = {str(m): str(r) for r, m in mirror.items()}
        return _run_xacro(xacro, p, entry, args, back=back, pk=pk)


def _run_xacro(
    xacro_mod: object,
    real: Path,
    entry: Path,
    args: dict[str, str],
    *,
    back: dict[str, str],
    pk: dict[str, Path],
) -> tuple[str, list[str]]:
    """Run xacro; returns the text and the (real) paths of the files it read."""
    n_inc = len(getattr(xacro_mod, "all_includes", []))
    try:
        doc = xacro_mod.process_file(str(entry), mappings=dict(args))  # type: ignore[attr-defined]
        text = doc.toprettyxml(indent="  ")
    except Exception as exc:  # xacro raises XacroException, but also KeyError/NameError from expressions
        msg = " ".join(str(exc).split())
        for mirror_dir, real_dir in back.items():
            msg = msg.replace(mirror_dir, real_dir)
        if "substitution args not supported" in msg or "ament_index_python" in msg:
            missing = sorted({n for n in _FIND.findall(real.read_text(errors="replace")) if n not in pk})
            if not missing and back:
                missing = sorted(
                    {
                        n
                        for d in back
                        for f in Path(d).rglob("*.xacro")
                        for n in _FIND.findall(f.read_text(errors="replace"))
                        if n not in pk
                    }
                )
            names = ", ".join(missing) or "?"
            raise CompileError(
                f"{real}: xacro $(find {names}): package not mapped; pass --package "
                f"{missing[0] if missing else 'NAME'}=DIR (known: {', '.join(sorted(pk)) or 'none'})"
            ) from None
        if "Undefined substitution argument" in msg:
            raise CompileError(f"{real}: xacro: {msg}; pass it with --xacro-arg NAME=VALUE") from None
        raise CompileError(f"{real}: xacro failed: {msg}") from None
    deps = [str(d) for d in getattr(xacro_mod, "all_includes", [])[n_inc:]]
    for mirror_dir, real_dir in back.items():
        text = text.replace(mirror_dir, real_dir)
        deps = [d.replace(mirror_dir, real_dir) for d in deps]
    return text, sorted(set(deps))
