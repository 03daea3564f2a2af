"""Reading robot description files: URDF, xacro and MJCF, with their meshes and an SRDF.

This module turns a description file into the XML that Pinocchio reads, with every mesh path
resolved to an absolute file or removed. It holds the services every description format uses;
the formats themselves are robot sources (``stiffopt/robots/urdf.py``, ``xacro.py``, ``mjcf.py``),
each a :class:`RobotFormat` registered in the entry-point group ``stiffopt.robot_formats``:

* **Formats** (:func:`format_for`, :func:`description_format`): a format claims a file by its
  name ending (``.xacro`` / ``.urdf.xacro``: expanded with the ``xacro`` package, with
  ``xacro_args``, as data: a whitelist evaluator in a bounded child process, see
  :func:`expand_xacro`) or, for any other name, by its root element (``<robot>``: URDF;
  ``<mujoco>``: MJCF, Pinocchio's MJCF reader).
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
import json
import os
import re
import signal
import subprocess
import sys
import warnings
import xml.etree.ElementTree as ET
import xml.parsers.expat
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from . import limits
from .errors import FileFormatError, InputError, LimitError, UnknownNameError
from .fileio import check_input_file, note_input, note_version
from .plugins import ROBOT_FORMATS

__all__ = [
    "MissingMeshWarning",
    "MissingMesh",
    "PreparedDescription",
    "RobotFormat",
    "format_for",
    "robot_formats",
    "description_format",
    "package_search_dirs",
    "resolve_mesh",
    "prepare_description",
    "read_srdf",
    "expand_xacro",
    "xacro_env_allowed",
    "check_sizes",
    "read_description",
    "root_element",
    "prepare_urdf",
    "prepare_as",
]

#: a format's registry name (``"urdf"``, ``"xacro"``, ``"mjcf"`` or a plugin's)
Format = str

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
        format: the :class:`RobotFormat` name (``"urdf"``, ``"xacro"``, ``"mjcf"``, ...).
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


# ---------------------------------------------------------------------- formats
class RobotFormat:
    """A robot description file format: which files it reads and how Pinocchio builds them.

    The extension point of the entry-point group ``stiffopt.robot_formats`` (a new format is one
    module with a subclass plus one entry point; ``stiffopt/robots/urdf.py`` is the model, and
    :func:`stiffopt.testing.check_robot_format` its conformance check). A format claims a file by
    its name (:attr:`name_endings`, e.g. ``.xacro``) or, for a name no format claims, by the
    root element of its XML (:attr:`root_tags`). Everything else (chain, locked joints, limits,
    compliances, the geometry retry without an unreadable mesh) is common to every format
    (:func:`stiffopt.robots.load.load_file`).

    Attributes:
        name: the registry name (``"urdf"``).
        kind: the word for messages (``"URDF"``).
        name_endings: file-name endings (lower case) that decide the format outright.
        root_tags: root elements of the files it reads (for names no format claims).
        takes_xacro: accepts ``xacro_args`` / ``xacro_env``.
        order: position in messages listing the formats (lower first).
    """

    name: ClassVar[str] = ""
    kind: ClassVar[str] = ""
    name_endings: ClassVar[tuple[str, ...]] = ()
    root_tags: ClassVar[tuple[str, ...]] = ()
    takes_xacro: ClassVar[bool] = False
    order: ClassVar[int] = 100

    def prepare(self, path: Path, search: list[Path], *, package_dirs: Sequence[str | Path] = (),
                xacro_args: Mapping[str, str] | None = None, xacro_env: Sequence[str] = ()
                ) -> PreparedDescription:
        """Read ``path`` (sizes checked before any tree is built: :func:`read_description`,
        :func:`check_sizes`) and resolve its meshes through ``search`` (:func:`resolve_mesh`)."""
        raise NotImplementedError

    def build_model(self, prep: PreparedDescription, pin: Any) -> Any:
        """The Pinocchio ``Model`` of a prepared description (``pin``: the pinocchio module)."""
        raise NotImplementedError

    def build_geometry(self, model: Any, prep: PreparedDescription, xml: str | None, gtype: Any,
                       pin: Any) -> Any:
        """The Pinocchio ``GeometryModel`` of type ``gtype`` (collision or visual); ``xml`` is
        ``prep.xml`` less the meshes dropped so far (:func:`drop_mesh`)."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"<robot description format {self.name!r}>"


_UNUSABLE: set[tuple[str, int]] = set()  # (name, id of the object) of format plugins reported as unusable


def robot_formats() -> list[RobotFormat]:
    """The usable description formats (``stiffopt.robot_formats``), in message order. A plugin
    that fails to import or is not a :class:`RobotFormat` subclass named as its entry point is
    left out with one warning naming it (a broken third-party format never stops the others)."""
    out = []
    for name in ROBOT_FORMATS.names():
        try:
            cls = ROBOT_FORMATS.get(name)  # an import failure is warned by the registry
        except UnknownNameError:
            continue
        if not (isinstance(cls, type) and issubclass(cls, RobotFormat)) or cls.name != name:
            if (name, id(cls)) not in _UNUSABLE:
                _UNUSABLE.add((name, id(cls)))
                warnings.warn(f"robot description format plugin {name!r} ({cls!r}) is not used: it is not a "
                              f"RobotFormat subclass whose name is {name!r} (stiffopt.description.RobotFormat)",
                              stacklevel=3)
            continue
        out.append(cls())
    return sorted(out, key=lambda f: (f.order, f.name))


def format_for(path: str | Path) -> RobotFormat:
    """The format of a description file: the one whose :attr:`~RobotFormat.name_endings` the
    name ends with (the longest ending), else the one whose :attr:`~RobotFormat.root_tags` holds
    the root element.

    Raises:
        FileFormatError: missing, empty or binary file, or a root element no format reads.
    """
    p = Path(path)
    name = p.name.lower()
    fmts = robot_formats()
    by_name = [(len(e), f) for f in fmts for e in f.name_endings if name.endswith(e)]
    if by_name:
        return max(by_name, key=lambda t: t[0])[1]
    labels = {f".{f.name}": f"{f.kind} file" for f in fmts}
    what = labels.get(p.suffix.lower(), "robot description file")
    root = root_element(p, what)
    for f in fmts:
        if root.tag in f.root_tags:
            return f
    expected = " or ".join(f"<{t}> ({f.kind})" for f in fmts for t in f.root_tags)
    endings = "".join(f"; a {f.kind} file must end in {' or '.join(f.name_endings)}"
                      for f in fmts if f.name_endings)
    raise FileFormatError(f"{what} {str(p)!r}: root element is <{root.tag}>, expected {expected}{endings}")


def description_format(path: str | Path) -> Format:
    """The name of the format of a description file (see :func:`format_for`)."""
    return format_for(path).name


def read_description(p: Path, what: str, *, binary: bool = False) -> bytes:
    """The bytes of a description file (``what``: ``"URDF file"``, ...), recorded as an input of
    an active study record; refused before it is read when larger than the ``description_mib``
    limit; empty files refused, and binary ones unless ``binary`` (a compressed format).

    Raises:
        FileFormatError, LimitError: one line naming the file.
    """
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
    note_input(p, raw)  # URDF, xacro, SRDF: the study store records every input file
    if not raw.strip():
        raise FileFormatError(f"{what} {str(p)!r} is empty")
    if not binary and b"\x00" in raw[:4096]:
        raise FileFormatError(f"{what} {str(p)!r} is binary, not XML")
    return raw


def _root_tag(raw: bytes) -> str:
    """The name of the first element (the rest of the file is not parsed)."""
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


def root_element(p: Path, what: str) -> ET.Element:
    """The parsed XML of a description file (read by :func:`read_description`; sizes checked by
    :func:`check_sizes` first, as MJCF when the root is ``<mujoco>``, else as URDF)."""
    raw = read_description(p, what)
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
def prepare_urdf(path: Path, text: str, search: list[Path], fmt: Format = "urdf") -> PreparedDescription:
    """A URDF text (read from ``path``, or expanded from it) with its meshes resolved (relative
    to the file's folder) or removed (in ``.missing``).

    Raises:
        FileFormatError: not well-formed XML, or a root element other than ``<robot>``.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise FileFormatError(f"URDF file {str(path)!r} is not well-formed XML: {exc}") from exc
    if root.tag != "robot":
        raise FileFormatError(f"URDF file {str(path)!r}: root element is <{root.tag}>, expected <robot>")
    missing = _urdf_resolve_meshes(root, search, path.parent)
    return PreparedDescription(path, fmt, xml=ET.tostring(root, encoding="unicode"), missing=missing)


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
    read_description(path, "xacro file")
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
    return prepare_as(format_for(p), p, package_dirs=package_dirs, xacro_args=xacro_args,
                      xacro_env=xacro_env)


def prepare_as(fmt: RobotFormat, path: Path, *, package_dirs: Sequence[str | Path] = (),
               xacro_args: Mapping[str, str] | None = None,
               xacro_env: Sequence[str] = ()) -> PreparedDescription:
    """:func:`prepare_description` of a file whose format is known (``fmt``)."""
    search = package_search_dirs(package_dirs)
    for d in package_dirs:
        if not Path(d).expanduser().is_dir():
            raise InputError(f"package folder {str(d)!r} does not exist or is not a folder")
    if xacro_args and not fmt.takes_xacro:
        raise InputError(f"xacro_args given, but {str(path)!r} is not a xacro file (name ends in .xacro)")
    if xacro_env and not fmt.takes_xacro:
        raise InputError(f"xacro_env given, but {str(path)!r} is not a xacro file (name ends in .xacro)")
    return fmt.prepare(path, search, package_dirs=package_dirs, xacro_args=xacro_args, xacro_env=xacro_env)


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
    root = root_element(p, "SRDF file")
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
