"""Reading robot description files: URDF, xacro and MJCF, with their meshes and an SRDF.

This module turns a description file into the XML that Pinocchio reads, with every mesh path
resolved to an absolute file or removed:

* **Formats** (:func:`description_format`): ``.urdf`` (or any ``<robot>`` XML), ``.xacro`` /
  ``.urdf.xacro`` (expanded with the ``xacro`` package, with ``xacro_args``, as data: a whitelist
  evaluator in a bounded child process, see :func:`expand_xacro`), ``.xml`` / ``.mjcf`` whose
  root is ``<mujoco>`` (Pinocchio's MJCF reader).
* **Sizes** (:func:`check_sizes`): joints, links, nesting and bytes are checked while the file
  is streamed, before any tree is built or Pinocchio reads it (limits ``joints``,
  ``description_mib``).
* **Meshes** (:func:`resolve_mesh`): ``package://PKG/rest`` is looked up, in order, in the
  ``package_dirs`` given (a folder that *is* ``PKG`` or that *contains* ``PKG``), the folders of
  ``ROS_PACKAGE_PATH``, ``<prefix>/share`` of every ``AMENT_PREFIX_PATH`` prefix, and the folders
  above the description file (a checkout laid out as ``PKG/urdf/robot.urdf`` resolves
  ``package://PKG/...``). ``file://`` and plain paths are taken relative to the description's
  folder; ``http(s)://`` meshes are never fetched. A mesh that is not a readable, non-empty regular
  file (e.g. ``/dev/zero``) counts as missing.
* A mesh that cannot be resolved is dropped from the description and reported as one
  :class:`MissingMeshWarning` naming the file and the link; that link then has no collision (or
  visual) geometry. Kinematics never need a mesh.
* **SRDF** (:func:`read_srdf`): the ``<disable_collisions link1= link2=/>`` pairs, as MoveIt uses
  them.

Every failure is a :class:`~stiffopt.errors.FileFormatError` or, for a size or time limit, a
:class:`~stiffopt.errors.LimitError` (one line, the file named).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from .errors import FileFormatError, InputError

__all__ = [
    "MissingMeshWarning",
    "MissingMesh",
    "PreparedDescription",
    "description_format",
    "package_search_dirs",
    "resolve_mesh",
    "prepare_description",
    "read_srdf",
    "expand_xacro",
    "xacro_env_allowed",
    "check_sizes",
]

Format = Literal["urdf", "xacro", "mjcf"]

#: meshes larger than this are refused (a mesh that big is a mistake, not a robot link)
MAX_MESH_BYTES = 512 * 2**20
#: at most this many missing-mesh warnings per description; the rest are summarised in one more
MAX_MESH_WARNINGS = 8


class MissingMeshWarning(UserWarning):
    """A mesh of a robot description could not be found or read; its link has no such geometry."""


@dataclass(frozen=True)
class MissingMesh:
    """A mesh reference that could not be resolved.

    Attributes:
        uri: the ``filename`` as written in the description.
        link: the link (URDF) or body (MJCF) that uses it.
        kind: ``"collision"`` or ``"visual"``.
        reason: why it was not used (not found, http, not a regular file, ...).
    """

    uri: str
    link: str
    kind: str
    reason: str


@dataclass
class PreparedDescription:
    """A description ready for Pinocchio.

    Attributes:
        path: the description file given.
        format: ``"urdf"``, ``"xacro"`` or ``"mjcf"``.
        xml: URDF text with absolute mesh paths (URDF and xacro); None for MJCF.
        mjcf_path: for MJCF, the file to read (a temporary copy with missing meshes removed when
            any were missing, else ``path``).
        missing: meshes left out.
    """

    path: Path
    format: Format
    xml: str | None = None
    mjcf_path: Path | None = None
    missing: list[MissingMesh] = field(default_factory=list)
    _tmp: Path | None = None

    def cleanup(self) -> None:
        """Delete the temporary MJCF copy, if one was written."""
        if self._tmp is not None:
            try:
                self._tmp.unlink()
            except OSError:
                pass
            self._tmp = None

    @property
    def unchecked_links(self) -> tuple[str, ...]:
        """Links that lost collision geometry (sorted, unique)."""
        return tuple(sorted({m.link for m in self.missing if m.kind == "collision"}))


# ---------------------------------------------------------------------- format
def description_format(path: str | Path) -> Format:
    """The format of a description file from its name and, for ``.xml``, its root element.

    Raises:
        FileFormatError: missing, empty or binary file, or a root element that is neither
            ``<robot>`` nor ``<mujoco>``.
    """
    p = Path(path)
    name = p.name.lower()
    if name.endswith(".xacro"):
        return "xacro"
    what = {".urdf": "URDF file", ".mjcf": "MJCF file"}.get(p.suffix.lower(), "robot description file")
    root = _root_element(p, what)
    if root.tag == "mujoco":
        return "mjcf"
    if root.tag == "robot":
        return "urdf"
    raise FileFormatError(
        f"{what} {str(p)!r}: root element is <{root.tag}>, expected <robot> (URDF) or "
        "<mujoco> (MJCF); a xacro file must end in .xacro")


def _read_bytes(p: Path, what: str) -> bytes:
    from . import limits
    from .errors import LimitError
    from .fileio import check_input_file

    check_input_file(p, what)  # missing, a folder, a FIFO/device, a name too long: one line
    mib = limits.get("description_mib")
    try:
        size = p.stat().st_size
    except OSError:
        size = 0
    if size > mib * 2**20:  # refused before it is read
        raise LimitError(f"{what} {str(p)!r} is {size} bytes, more than the limit of {mib} MiB; "
                         "raise it with --limit description_mib=N")
    try:
        with open(p, "rb") as fh:
            raw = fh.read(mib * 2**20 + 1)
    except OSError as exc:
        raise FileFormatError(f"{what} {str(p)!r} cannot be read: {exc.strerror or exc}") from exc
    from .fileio import note_input

    note_input(p, raw)  # URDF, xacro, SRDF: the study store records every input file
    if not raw.strip():
        raise FileFormatError(f"{what} {str(p)!r} is empty")
    if b"\x00" in raw[:4096]:
        raise FileFormatError(f"{what} {str(p)!r} is binary, not XML")
    return raw


def _root_tag(raw: bytes) -> str:
    """The name of the first element (the rest of the file is not parsed)."""
    import xml.parsers.expat

    found: list[str] = []

    class _Found(Exception):
        pass

    def start(name, attrs):
        found.append(name)
        raise _Found

    parser = xml.parsers.expat.ParserCreate()
    parser.StartElementHandler = start
    try:
        parser.Parse(raw, True)
    except (_Found, xml.parsers.expat.ExpatError):
        pass
    return found[0] if found else ""


def _root_element(p: Path, what: str) -> ET.Element:
    raw = _read_bytes(p, what)
    # joints, links, nesting and size are checked before any parser builds a tree
    check_sizes(raw, p, what, "mjcf" if _root_tag(raw) == "mujoco" else "urdf")
    try:
        return ET.fromstring(raw)
    except ET.ParseError as exc:
        raise FileFormatError(f"{what} {str(p)!r} is not well-formed XML: {exc}") from exc


# ---------------------------------------------------------------------- package folders
def package_search_dirs(package_dirs: Sequence[str | Path] = (), env: Mapping[str, str] | None = None
                        ) -> list[Path]:
    """Folders searched for ``package://`` meshes and ``$(find PKG)``, in order: the given
    ``package_dirs``, ``ROS_PACKAGE_PATH``, then ``<prefix>/share`` of each ``AMENT_PREFIX_PATH``
    prefix. (The folders above the description file come last; see :func:`resolve_mesh`.)"""
    env = os.environ if env is None else env
    out: list[Path] = [Path(d).expanduser() for d in package_dirs]
    for d in env.get("ROS_PACKAGE_PATH", "").split(os.pathsep):
        if d:
            out.append(Path(d))
    for d in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if d:
            out.append(Path(d) / "share")
    return out


def find_package(pkg: str, search_dirs: Sequence[Path], start: Path | None = None) -> Path | None:
    """The folder of package ``pkg``: a search folder named ``pkg`` or holding ``pkg``, else a
    folder above ``start`` (a file or folder) named ``pkg`` or holding ``pkg``."""
    if not pkg or "/" in pkg or pkg in (".", ".."):
        return None
    for d in search_dirs:
        if d.name == pkg and d.is_dir():
            return d
        if (d / pkg).is_dir():
            return d / pkg
    if start is not None:
        for a in list(Path(start).resolve().parents)[:8]:
            if a.name == pkg:
                return a
            if (a / pkg).is_dir():
                return a / pkg
    return None


def check_mesh_file(p: Path) -> str:
    """Why ``p`` cannot be used as a mesh ("" if it can): missing, not a regular file, empty,
    unreadable or too large."""
    try:
        if not p.exists():
            return "not found"
        if not p.is_file():
            return "not a regular file"
        size = p.stat().st_size
        if size == 0:
            return "empty file"
        if size > MAX_MESH_BYTES:
            return f"larger than {MAX_MESH_BYTES // 2**20} MiB"
        with open(p, "rb"):
            pass
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    return ""


def resolve_mesh(uri: str, search_dirs: Sequence[Path], base_dir: Path) -> tuple[Path | None, str]:
    """Resolve a mesh reference to a usable file.

    Args:
        uri: ``package://PKG/rest``, ``file:///abs``, ``http(s)://...`` or a path (relative to
            ``base_dir``, the description file's folder).
        search_dirs: from :func:`package_search_dirs`.
        base_dir: folder of the description file (also the start of the upward package search).

    Returns:
        ``(path, "")`` or ``(None, reason)``.
    """
    u = uri.strip()
    low = u.lower()
    if low.startswith(("http://", "https://", "ftp://")):
        return None, "a URL (meshes are never downloaded)"
    if low.startswith("package://"):
        rest = u[len("package://"):]
        pkg, _, rel = rest.partition("/")
        root = find_package(pkg, search_dirs, base_dir / "_")
        if root is None:
            return None, (f"package {pkg!r} not found (give --package-dir or robot.package_dirs, or set "
                          "ROS_PACKAGE_PATH / AMENT_PREFIX_PATH)")
        p = root / rel
    elif low.startswith("file://"):
        p = Path(u[len("file://"):])
    else:
        p = Path(u).expanduser()
        if not p.is_absolute():
            p = base_dir / p
    why = check_mesh_file(p)
    if why:
        return None, f"{why}: {p}"
    return p.resolve(), ""


# ---------------------------------------------------------------------- URDF
def _urdf_resolve_meshes(root: ET.Element, search: list[Path], base_dir: Path) -> list[MissingMesh]:
    missing: list[MissingMesh] = []
    for link in root.findall("link"):
        lname = link.get("name", "?")
        for kind in ("collision", "visual"):
            for el in list(link.findall(kind)):
                mesh = el.find("geometry/mesh")
                if mesh is None:
                    continue
                uri = mesh.get("filename", "")
                p, why = resolve_mesh(uri, search, base_dir) if uri else (None, "no filename")
                if p is None:
                    link.remove(el)
                    missing.append(MissingMesh(uri, lname, kind, why))
                else:
                    mesh.set("filename", str(p))
    return missing


def drop_mesh(xml: str, path: str) -> tuple[str, list[tuple[str, str]]]:
    """Remove every collision/visual element that uses the mesh file ``path`` from URDF text.

    Returns:
        the new text and the (link, kind) pairs removed.
    """
    root = ET.fromstring(xml)
    removed = []
    for link in root.findall("link"):
        for kind in ("collision", "visual"):
            for el in list(link.findall(kind)):
                mesh = el.find("geometry/mesh")
                if mesh is not None and mesh.get("filename") == path:
                    link.remove(el)
                    removed.append((link.get("name", "?"), kind))
    return ET.tostring(root, encoding="unicode"), removed


# ---------------------------------------------------------------------- xacro
#: deepest element nesting accepted in a URDF or xacro file (URDF needs about 6)
MAX_XML_DEPTH = 100
#: strings a xacro expression may produce (characters)
MAX_XACRO_STRING = 1_000_000

_ENV_ALLOWED: list[frozenset[str]] = []


@contextlib.contextmanager
def xacro_env_allowed(names: Sequence[str]) -> Iterator[None]:
    """Inside the block, xacro files may read the environment variables ``names`` with
    ``$(env NAME)`` / ``$(optenv NAME ...)`` (the CLI's ``--xacro-env NAME``)."""
    ok = frozenset(_check_env_names(names, "--xacro-env"))
    _ENV_ALLOWED.append(ok)
    try:
        yield
    finally:
        _ENV_ALLOWED.remove(ok)


def _check_env_names(names: Sequence[str] | None, what: str) -> list[str]:
    import re

    if isinstance(names, str):
        names = [names]
    out = []
    for n in names or ():
        if not isinstance(n, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,127}", n):
            raise InputError(f"{what} {str(n)[:60]!r} is not an environment variable name (letters, "
                             "digits and _)")
        out.append(n)
    return out


def expand_xacro(path: Path, xacro_args: Mapping[str, str] | None, search_dirs: Sequence[Path],
                 xacro_env: Sequence[str] = (), package_dirs: Sequence[str | Path] = ()) -> str:
    """Expand a xacro file to URDF text, as data: ``${...}`` expressions are evaluated by a
    whitelist evaluator (arithmetic, comparisons, properties, math and the xacro functions; see
    :mod:`stiffopt._xacro_child` and docs/robots.md, "Trust"), in a child process bounded in
    time and memory (limits ``xacro_seconds`` and ``xacro_mib``).

    * ``$(find PKG)`` resolves through ``search_dirs`` and the ROS packages (folders with a
      ``package.xml``) above the file; ``$(arg NAME)`` from ``xacro_args``.
    * ``xacro:include`` and ``load_yaml`` read only files inside the file's folder, the given
      ``package_dirs`` and the packages ``$(find)`` resolved.
    * ``$(env NAME)`` / ``$(optenv NAME)`` only for the names in ``xacro_env`` (and those
      allowed with :func:`xacro_env_allowed`); the values read and every xacro arg go into the
      study's input record (a changed value refuses a resume).

    Raises:
        FileFormatError: the ``xacro`` package is missing, or expansion fails or is refused (one
            line naming the file; never file contents or environment values).
        LimitError: a size or time limit was reached.
    """
    import json
    import subprocess
    import sys

    from . import limits
    from .errors import LimitError
    from .fileio import note_input, note_version

    _read_bytes(path, "xacro file")
    try:
        import xacro  # the child imports it; refuse early when it is missing
        import yaml
    except ImportError as exc:
        raise FileFormatError(
            f"xacro file {str(path)!r}: the 'xacro' package is not installed (pip install xacro)") from exc
    args = {str(k): str(v) for k, v in (xacro_args or {}).items()}
    names = set(_check_env_names(list(xacro_env or ()), "xacro_env"))
    for s in _ENV_ALLOWED:
        names |= s
    env_values = {n: os.environ.get(n) for n in sorted(names)}
    roots = [str(Path(os.path.abspath(path)).parent), str(Path(path).resolve().parent),
             *(str(Path(d).expanduser()) for d in package_dirs)]
    max_bytes = limits.get("description_mib") * 2**20
    seconds = limits.get("xacro_seconds")
    # the absolute path: the file's own relative reads (load_yaml, include) start from its folder
    req = {"path": os.path.abspath(path), "args": args, "roots": roots, "search_dirs": [str(d) for d in search_dirs],
           "env": env_values, "max_file_bytes": max_bytes, "max_depth": MAX_XML_DEPTH,
           "max_macros": 20 * limits.get("joints"), "max_elements": 4 * limits.get("joints") + 16,
           "max_str": MAX_XACRO_STRING,
           "max_memory_bytes": limits.get("xacro_mib") * 2**20, "max_seconds": seconds,
           # where xacro and yaml are installed (-I leaves out PYTHONPATH and the user site)
           "sys_path": sorted({str(Path(m.__file__).resolve().parent.parent) for m in (xacro, yaml)})}
    child = Path(__file__).with_name("_xacro_child.py")
    try:
        proc = subprocess.Popen([sys.executable, "-I", "-X", "utf8", str(child)], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env={},
                                cwd=os.getcwd(), start_new_session=True)
    except OSError as exc:
        raise FileFormatError(f"xacro file {str(path)!r}: the expansion process could not start: "
                              f"{exc.strerror or exc}") from exc
    try:
        out, _ = proc.communicate(json.dumps(req).encode() + b"\n", timeout=seconds)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise LimitError(f"xacro file {str(path)!r} took more than {seconds} s to expand (a macro "
                         "that expands without end?); raise the limit with --limit xacro_seconds=N "
                         "if the file is that large") from None
    finally:
        if proc.poll() is None:  # pragma: no cover - interrupted
            proc.kill()
            proc.wait()
    try:
        ans = json.loads(out.decode("utf-8").splitlines()[-1])
    except (ValueError, IndexError, UnicodeDecodeError):
        ans = None
    if not isinstance(ans, dict):
        import signal

        rc = proc.returncode
        cpu_signals = {getattr(signal, n) for n in ("SIGXCPU", "SIGKILL") if hasattr(signal, n)}
        if rc is not None and rc < 0 and -rc in cpu_signals:
            raise LimitError(f"xacro file {str(path)!r} took more than {seconds} s of CPU to expand; "
                             "raise the limit with --limit xacro_seconds=N")
        raise LimitError(f"xacro file {str(path)!r}: the expansion ran out of its "
                         f"{limits.get('xacro_mib')} MiB of memory or was stopped (exit {rc}); raise "
                         "the limit with --limit xacro_mib=N")
    if not ans.get("ok"):
        msg = _scrub(str(ans.get("message", "")), env_values)
        kind = ans.get("kind")
        if kind == "memory":
            raise LimitError(f"xacro file {str(path)!r}: the expansion needs more than "
                             f"{limits.get('xacro_mib')} MiB of memory; raise the limit with "
                             "--limit xacro_mib=N")
        if kind == "limit":
            raise LimitError(f"xacro file {str(path)!r}: {msg}")
        if kind == "missing":
            raise FileFormatError(f"xacro file {str(path)!r}: {msg}")
        raise FileFormatError(f"xacro file {str(path)!r} could not be expanded: {msg}")
    for inc in ans.get("includes") or ():  # the study store records every input file
        note_input(inc)
    for name in ans.get("env_read") or ():  # ... and every value the description read
        v = env_values.get(name)
        note_version(f"xacro env {name}", "unset" if v is None else
                     "sha256 " + hashlib.sha256(v.encode("utf-8", "surrogateescape")).hexdigest())
    for k, v in sorted(args.items()):
        note_version(f"xacro arg {k}", "sha256 " + hashlib.sha256(v.encode("utf-8", "surrogateescape")).hexdigest())
    for m in (ans.get("messages") or [])[:3]:
        warnings.warn(f"{path.name}: xacro: {_scrub(' '.join(str(m).split())[:200], env_values)}",
                      UserWarning, stacklevel=3)
    return str(ans["xml"])


def _scrub(msg: str, env_values: Mapping[str, str | None]) -> str:
    """``msg`` without the values of the environment variables given to the expansion."""
    for name, v in sorted(env_values.items(), key=lambda kv: -len(kv[1] or "")):
        if v and len(v) >= 2:
            msg = msg.replace(v, f"<value of {name}>")
    return msg


# ---------------------------------------------------------------------- sizes
def check_sizes(text: str | bytes, p: Path, what: str, fmt: Format) -> None:
    """Refuse a description too large for Pinocchio before it sees it: more than the ``joints``
    limit of joints or links (bodies in MJCF), elements nested deeper than
    :data:`MAX_XML_DEPTH` (for MJCF, the joints limit plus that), or more bytes than the
    ``description_mib`` limit.

    Raises:
        LimitError: one line naming the file, the count and the limit.
        FileFormatError: not well-formed XML.
    """
    import xml.parsers.expat

    from . import limits
    from .errors import LimitError

    data = text.encode("utf-8") if isinstance(text, str) else text
    max_bytes = limits.get("description_mib") * 2**20
    if len(data) > max_bytes:
        raise LimitError(f"{what} {str(p)!r} is {len(data)} bytes, more than the limit of "
                         f"{limits.get('description_mib')} MiB; raise it with --limit description_mib=N")
    max_joints = limits.get("joints")
    max_depth = MAX_XML_DEPTH + (max_joints if fmt == "mjcf" else 0)
    counts = {"joint": 0, "link": 0, "body": 0}
    depth = [0]
    parser = xml.parsers.expat.ParserCreate()

    def start(name, attrs):
        depth[0] += 1
        if depth[0] > max_depth:
            raise LimitError(f"{what} {str(p)!r} nests elements more than {max_depth} deep")
        if name in counts and (depth[0] == 2 or fmt == "mjcf"):
            counts[name] += 1
            if counts[name] > max_joints + (name != "joint"):
                kind = {"joint": "joints", "link": "links", "body": "bodies"}[name]
                raise LimitError(f"{what} {str(p)!r} has more than {counts[name] - 1} {kind}; the "
                                 f"limit is {max_joints} joints (and one link more); raise it with "
                                 "--limit joints=N")

    def end(name):
        depth[0] -= 1

    parser.StartElementHandler, parser.EndElementHandler = start, end
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        raise FileFormatError(f"{what} {str(p)!r} is not well-formed XML: "
                              f"{xml.parsers.expat.ErrorString(exc.code)} (line {exc.lineno})") from None


# ---------------------------------------------------------------------- MJCF
def _mjcf_prepare(path: Path, search: list[Path]) -> PreparedDescription:
    import tempfile

    root = _root_element(path, "MJCF file")
    comp = root.find("compiler")
    meshdir = comp.get("meshdir", "") if comp is not None else ""
    assetdir = comp.get("assetdir", "") if comp is not None else ""
    base = path.parent / (meshdir or assetdir)
    files: dict[str, tuple[Path | None, str, str]] = {}
    for asset in root.iter("asset"):
        for m in asset.findall("mesh"):
            f = m.get("file")
            if not f:
                continue
            name = m.get("name") or Path(f).stem
            p, why = resolve_mesh(f, search, base)
            files[name] = (p, why, f)
            if p is not None:
                m.set("file", str(p))
    bad = {n for n, (p, _, _) in files.items() if p is None}
    prep = PreparedDescription(path, "mjcf", mjcf_path=path)
    if not bad:
        return prep

    def walk(body: ET.Element, bname: str) -> None:
        for g in list(body.findall("geom")):
            if g.get("mesh") in bad:
                cls = g.get("class", "")
                kind = "visual" if ("visual" in cls or g.get("contype") == "0") else "collision"
                body.remove(g)
                p, why, f = files[g.get("mesh")]
                prep.missing.append(MissingMesh(f, bname, kind, why))
        for b in body.findall("body"):
            walk(b, b.get("name", "?"))

    for wb in root.findall("worldbody"):
        walk(wb, "world")
    for asset in root.iter("asset"):
        for m in list(asset.findall("mesh")):
            if (m.get("name") or Path(m.get("file", "")).stem) in bad:
                asset.remove(m)
    fd, tmp = tempfile.mkstemp(prefix="stiffopt_mjcf_", suffix=".xml")
    with os.fdopen(fd, "w") as fh:
        fh.write(ET.tostring(root, encoding="unicode"))
    prep.mjcf_path = Path(tmp)
    prep._tmp = Path(tmp)
    return prep


# ---------------------------------------------------------------------- entry
def prepare_description(path: str | Path, *, package_dirs: Sequence[str | Path] = (),
                        xacro_args: Mapping[str, str] | None = None,
                        xacro_env: Sequence[str] = ()) -> PreparedDescription:
    """Read a description file and resolve its meshes (see the module docstring). Its size,
    joint and link counts and nesting are checked (:func:`check_sizes`) before any XML tree is
    built; a xacro file is expanded by :func:`expand_xacro` (``xacro_env``: the environment
    variables it may read).

    Missing meshes are in ``.missing``; call :func:`warn_missing` to report them.
    """
    p = Path(path).expanduser()
    fmt = description_format(p)
    search = package_search_dirs(package_dirs)
    for d in package_dirs:
        if not Path(d).expanduser().is_dir():
            raise InputError(f"package folder {str(d)!r} does not exist or is not a folder")
    if xacro_args and fmt != "xacro":
        raise InputError(f"xacro_args given, but {str(p)!r} is not a xacro file (name ends in .xacro)")
    if xacro_env and fmt != "xacro":
        raise InputError(f"xacro_env given, but {str(p)!r} is not a xacro file (name ends in .xacro)")
    if fmt == "mjcf":
        return _mjcf_prepare(p, search)
    if fmt == "xacro":
        text = expand_xacro(p, xacro_args, search, xacro_env=xacro_env, package_dirs=package_dirs)
        check_sizes(text, p, "URDF expanded from xacro file", "urdf")
    else:
        text = _read_bytes(p, "URDF file").decode("utf-8", errors="replace")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise FileFormatError(f"URDF file {str(p)!r} is not well-formed XML: {exc}") from exc
    if root.tag != "robot":
        raise FileFormatError(f"URDF file {str(p)!r}: root element is <{root.tag}>, expected <robot>")
    missing = _urdf_resolve_meshes(root, search, p.parent)
    return PreparedDescription(p, fmt, xml=ET.tostring(root, encoding="unicode"), missing=missing)


def warn_missing(path: Path, missing: Sequence[MissingMesh], stacklevel: int = 3) -> None:
    """Report missing meshes as :class:`MissingMeshWarning`: one warning per missing collision
    mesh file (naming the file and its links; at most :data:`MAX_MESH_WARNINGS`, then one
    summary), and one warning for all missing visual-only meshes (they affect displays only)."""
    by_file: dict[str, list[MissingMesh]] = {}
    for m in missing:
        by_file.setdefault(m.uri, []).append(m)
    coll = [(u, ms) for u, ms in by_file.items() if any(m.kind == "collision" for m in ms)]
    vis = [(u, ms) for u, ms in by_file.items() if not any(m.kind == "collision" for m in ms)]
    for uri, ms in coll[:MAX_MESH_WARNINGS]:
        links = sorted({m.link for m in ms})
        warnings.warn(
            f"{path.name}: mesh {uri!r} of link{'s' if len(links) > 1 else ''} {', '.join(links)} "
            f"not used ({ms[0].reason}); {'they have' if len(links) > 1 else 'that link has'} no "
            "collision geometry from it and is not checked for collisions",
            MissingMeshWarning, stacklevel=stacklevel)
    if len(coll) > MAX_MESH_WARNINGS:
        rest = coll[MAX_MESH_WARNINGS:]
        links = sorted({m.link for _, ms in rest for m in ms})
        warnings.warn(
            f"{path.name}: {len(rest)} more collision mesh{'es' if len(rest) > 1 else ''} not used (links {', '.join(links)}); "
            "give the package folders with --package-dir or robot.package_dirs", MissingMeshWarning,
            stacklevel=stacklevel)
    if vis:
        links = sorted({m.link for _, ms in vis for m in ms})
        first = vis[0][1][0]
        warnings.warn(
            f"{path.name}: {len(vis)} visual mesh{'es' if len(vis) > 1 else ''} not used (e.g. "
            f"{first.uri!r}: {first.reason}); links {', '.join(links)} are drawn without them",
            MissingMeshWarning, stacklevel=stacklevel)


# ---------------------------------------------------------------------- SRDF
def read_srdf(path: str | Path, links: Sequence[str] | None = None) -> frozenset[frozenset[str]]:
    """The disabled collision pairs of an SRDF file (``<disable_collisions link1= link2=/>``).

    Args:
        links: the robot's link names; pairs naming other links are ignored (an SRDF often covers
            a larger robot than the loaded chain), but an SRDF sharing no link is an error.

    Raises:
        FileFormatError: missing or malformed file, or no pair names a link of the robot.
    """
    p = Path(path).expanduser()
    root = _root_element(p, "SRDF file")
    if root.tag != "robot":
        raise FileFormatError(f"SRDF file {str(p)!r}: root element is <{root.tag}>, expected <robot>")
    pairs = set()
    n_all = 0
    for el in root.iter("disable_collisions"):
        a, b = el.get("link1"), el.get("link2")
        if not a or not b:
            raise FileFormatError(f"SRDF file {str(p)!r}: <disable_collisions> needs link1 and link2")
        n_all += 1
        if links is None or (a in links and b in links):
            pairs.add(frozenset((a, b)))
    if links is not None and n_all and not pairs:
        raise FileFormatError(
            f"SRDF file {str(p)!r}: none of its {n_all} disabled pairs names two links of this robot")
    return frozenset(pairs)
