"""Files stiffopt can trust: atomic output files that never follow links, one-line errors for full
disks and unusable inputs, and a record of every input file a computation read.

Writing (every output file of stiffopt goes through here):

- :func:`write_text` / :func:`write_bytes` / :func:`replacing` / :func:`temp_path` write to a
  temporary file *in the target's folder* (created with ``O_EXCL | O_NOFOLLOW``) and rename it into
  place with ``os.replace``. A crash leaves the old file or the new one, never half of one; a
  symbolic link at the target name is *replaced* by the file, never written through.
- :func:`ensure_dir` creates an output folder and refuses a folder that is a symbolic link or a
  path that is a file (every folder option: study ``--out``, ``report/``, ``--plots``, path
  ``--out``).
- Ownership: in a folder stiffopt writes into (a results folder, ``report/``, a plots folder),
  a write with ``owned=True`` refuses a file of that name that stiffopt did not write
  (:func:`may_write`, the one question "may stiffopt write this path"); the names it wrote are
  listed in the folder's manifest :data:`MANIFEST_NAME` (recorded before the rename, under a
  lock on the folder, so a crash never leaves an unlisted file of ours).
- an ``OSError`` while writing (``ENOSPC`` "No space left on device", ``EACCES``, ``ENAMETOOLONG``,
  ...) becomes an :class:`~stiffopt.errors.OutputError` with one line naming the file.

Reading:

- :func:`check_input_file` refuses folders, FIFOs and devices with one line that says so (not
  "does not exist"), and files larger than a limit.
- :func:`record_inputs` collects, while it is active, the SHA-256 of every input file that the
  loaders report with :func:`note_input` (URDFs, xacro includes, SRDFs, compliance files, meshes)
  and the versions of the plugins used (:func:`note_version`). A study stores the record and
  refuses to resume when a file changed.

JSON (every JSON file and ``--json`` output of stiffopt goes through :func:`to_jsonable`):

- :func:`to_jsonable` / :func:`json_dumps`: the one converter to strict JSON (RFC 8259), with one
  policy for the numbers JSON cannot hold (see :func:`to_jsonable`).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import math
import os
import stat
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

from .errors import FileFormatError, OutputError

__all__ = [
    "write_text",
    "write_bytes",
    "replacing",
    "temp_path",
    "save_figure",
    "ensure_dir",
    "refuse_symlink",
    "may_write",
    "check_may_write",
    "foreign_files",
    "claim",
    "MANIFEST_NAME",
    "os_reason",
    "output_error",
    "check_input_file",
    "record_inputs",
    "note_input",
    "note_version",
    "file_sha256",
    "native_stderr",
    "NativeMessageWarning",
    "to_jsonable",
    "json_dumps",
]

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)


# ---------------------------------------------------------------------------------- JSON
def to_jsonable(obj: Any) -> Any:
    """``obj`` as plain JSON data (dicts with string keys, lists, str, int, float, bool, None).

    Arrays (numpy or anything with ``tolist``) become lists, numpy scalars Python numbers, tuples
    lists, mapping keys strings, and objects with a ``to_json()`` method (the typed records, e.g.
    :class:`stiffopt.study.record.TargetResult`) their JSON data.

    Non-finite numbers: **NaN, +inf and -inf all become ``null``** ("no finite value"). JSON has
    no literal for them (Python's ``Infinity``/``NaN`` are not JSON and most readers refuse them),
    and ``null`` is what JavaScript's ``JSON.stringify``, pydantic and pandas write and read, so a
    numeric field stays numeric for jq, pandas or a spreadsheet, and a results store written
    before this converter existed (which stored ``null``) reads the same. A field whose value can
    be unbounded says so in its documentation: e.g. a ``clearance`` margin is ``null`` when the
    robot has nothing to collide with (+inf), a ``worst`` value ``null`` when it was never found.
    """
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    to_json = getattr(obj, "to_json", None)
    if callable(to_json):
        return to_jsonable(to_json())
    tolist = getattr(obj, "tolist", None)  # numpy arrays and scalars (np.float64 is a float already)
    if callable(tolist):
        return to_jsonable(tolist())
    return obj


def json_dumps(obj: Any, **kw: Any) -> str:
    """``json.dumps`` of :func:`to_jsonable` ``(obj)`` as strict JSON (``allow_nan=False``); keyword
    arguments (``indent``, ``sort_keys``, ...) as for ``json.dumps``."""
    return json.dumps(to_jsonable(obj), allow_nan=False, **kw)


# ---------------------------------------------------------------------------------- errors
def os_reason(exc: OSError) -> str:
    """One short line for an ``OSError``: its ``strerror`` (e.g. ``No space left on device``)."""
    if exc.errno == errno.ENOSPC:
        return "No space left on device (free some space and run the same command again)"
    if exc.errno == errno.ENAMETOOLONG:
        return "File name too long (at most 255 bytes per name)"
    if exc.errno == errno.ELOOP:
        return "is a symbolic link (stiffopt never writes through links; remove it)"
    text = exc.strerror or str(exc) or type(exc).__name__
    return text.splitlines()[0] if text else type(exc).__name__


def output_error(path: str | Path, exc: OSError, what: str = "write") -> OutputError:
    """An :class:`OutputError` ``cannot write 'PATH': REASON`` (errno kept)."""
    err = OutputError(f"cannot {what} {_short(path)!r}: {os_reason(exc)}")
    err.errno = exc.errno
    return err


def _short(path: str | Path, limit: int = 200) -> str:
    s = str(path)
    return s if len(s) <= limit else s[:limit - 3] + "..."


# ---------------------------------------------------------------------------------- writing
def refuse_symlink(path: str | Path, what: str = "output") -> None:
    """Raise :class:`OutputError` when ``path`` is a symbolic link (of any target)."""
    p = Path(path)
    try:
        link = p.is_symlink()
    except OSError as exc:
        raise output_error(p, exc, "check") from None
    if link:
        raise OutputError(f"{what} {_short(p)!r} is a symbolic link; stiffopt never writes "
                          f"through links (remove it or choose another folder)")


def ensure_dir(path: str | Path, what: str = "output folder", *, allow_link: bool = False) -> Path:
    """Create the folder ``path`` (and its parents); refuse a file or (unless ``allow_link``) a
    symbolic link at ``path``.

    Raises:
        OutputError: the path is a file, a link, or cannot be created (e.g. a full disk).
    """
    p = Path(path)
    if str(path) == "":
        raise OutputError(f"{what} is an empty path; give a folder name")
    if not allow_link:
        refuse_symlink(p, what)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{what} {_short(p)!r} exists and is a file, not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise output_error(p, exc, f"create the {what}") from None
    return p


def _tmp_name(path: Path, suffix: str = "") -> Path:
    # the name is shortened so that a 255-byte target name still has a temporary sibling
    stem = path.name[:120]
    return path.with_name(f".{stem}.{os.getpid()}.{os.urandom(3).hex()}.tmp{suffix}")


def _check_target(path: Path) -> None:
    if len(os.fsencode(path.name)) > 255:
        raise OutputError(f"cannot write {_short(path)!r}: File name too long (at most 255 bytes "
                          f"per name)")
    if path.is_dir() and not path.is_symlink():
        raise OutputError(f"cannot write {_short(path)!r}: it is a folder; remove it or choose "
                          f"another name")
    parent = path.parent
    if not parent.is_dir():
        raise OutputError(f"cannot write {_short(path)!r}: folder {_short(parent)!r} does not exist")


@contextlib.contextmanager
def replacing(path: str | Path, mode: str = "w", *, newline: str | None = None,
              encoding: str | None = "utf-8", fsync: bool = False, owned: bool = False
              ) -> Iterator[IO[Any]]:
    """An open temporary file that replaces ``path`` when the block ends without an error.

    ``mode`` is ``"w"`` (text) or ``"wb"``. The temporary file is in ``path``'s folder, created
    with ``O_EXCL | O_NOFOLLOW``; a link at ``path`` is replaced, never followed. ``owned``: the
    file belongs to a folder stiffopt owns (see :func:`claim`): a file there that stiffopt did
    not write is refused, and the name is recorded in the folder's manifest.

    Raises:
        OutputError: the file cannot be written (one line with the reason, e.g. a full disk), or
            (``owned``) a file stiffopt did not write is at ``path``.
    """
    p = Path(path)
    _check_target(p)
    if owned:
        claim(p)
    tmp = _tmp_name(p)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC, 0o644)
    except OSError as exc:
        raise output_error(p, exc) from None
    binary = "b" in mode
    try:
        fh = os.fdopen(fd, "wb" if binary else "w", **({} if binary else
                                                        {"newline": newline, "encoding": encoding}))
    except BaseException:
        os.close(fd)
        _unlink(tmp)
        raise
    try:
        with fh:
            yield fh
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
        os.replace(tmp, p)
    except OSError as exc:
        _unlink(tmp)
        raise output_error(p, exc) from None
    except BaseException:
        _unlink(tmp)
        raise


def write_bytes(path: str | Path, data: bytes, *, fsync: bool = False, owned: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`replacing`); returns the path."""
    with replacing(path, "wb", fsync=fsync, owned=owned) as fh:
        fh.write(data)
    return Path(path)


def write_text(path: str | Path, text: str, *, fsync: bool = False, owned: bool = False) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`replacing`); returns the path."""
    return write_bytes(path, text.encode("utf-8"), fsync=fsync, owned=owned)


@contextlib.contextmanager
def temp_path(path: str | Path, *, owned: bool = False) -> Iterator[Path]:
    """A temporary path (same folder, same suffix) for libraries that write to a file name
    (``Figure.savefig``); renamed onto ``path`` when the block ends without an error. ``owned``
    as in :func:`replacing`.

    Raises:
        OutputError: the file cannot be written (e.g. a full disk).
    """
    p = Path(path)
    _check_target(p)
    if owned:
        claim(p)
    tmp = _tmp_name(p, p.suffix)
    try:  # reserve the name without following links
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC, 0o644))
    except OSError as exc:
        raise output_error(p, exc) from None
    try:
        yield tmp
        os.replace(tmp, p)
    except OSError as exc:
        _unlink(tmp)
        raise output_error(p, exc) from None
    except BaseException:
        _unlink(tmp)
        raise


def save_figure(fig: Any, path: str | Path, *, owned: bool = False, **savefig_kw: Any) -> Path:
    """``fig.savefig`` into a temporary file renamed onto ``path`` (format from the suffix);
    a link at ``path`` is replaced, never written through. ``owned`` as in :func:`replacing`.

    Raises:
        OutputError: the file cannot be written (e.g. a full disk).
    """
    p = Path(path)
    savefig_kw.setdefault("format", p.suffix.lower()[1:] or "png")
    with temp_path(p, owned=owned) as tmp:
        fig.savefig(tmp, **savefig_kw)
    return p


# ---------------------------------------------------------------------------------- ownership
#: the manifest of a folder stiffopt writes into: the names of the files stiffopt wrote there
MANIFEST_NAME = ".stiffopt-files.json"
# stiffopt's own temporary files (:func:`_tmp_name`, the store's creation): a killed run's leftovers
_TEMPORARY = __import__("re").compile(r"\..+\.\d+(\.[0-9a-f]{6})?\.tmp.*")
_MANIFEST_APP = "stiffopt-files"


def _read_manifest(folder: Path) -> set[str]:
    p = folder / MANIFEST_NAME
    try:
        fd = os.open(p, os.O_RDONLY | _NOFOLLOW | _CLOEXEC)
    except FileNotFoundError:
        return set()
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise OutputError(f"{_short(p)!r} is a symbolic link; stiffopt never reads or writes "
                              f"its manifest through a link (remove it)") from None
        raise output_error(p, exc, "read") from None

    try:
        with os.fdopen(fd, "rb") as fh:
            data = json.loads(fh.read(1 << 22).decode("utf-8"))
        if not (isinstance(data, dict) and data.get("app") == _MANIFEST_APP
                and isinstance(data.get("files"), list)
                and all(isinstance(n, str) for n in data["files"])):
            raise ValueError
    except (ValueError, UnicodeDecodeError, OSError):
        raise OutputError(f"{_short(p)!r} is not a stiffopt manifest (the list of files stiffopt "
                          f"wrote in this folder); remove it if it is yours") from None
    return set(data["files"])


@contextlib.contextmanager
def _folder_lock(folder: Path) -> Iterator[None]:
    """An exclusive ``flock`` on the folder itself (parallel figure writers share a manifest)."""
    import fcntl

    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | _CLOEXEC)
    except OSError as exc:
        raise output_error(folder, exc, "open the folder") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def may_write(path: str | Path) -> bool:
    """May stiffopt write ``path`` in a folder it writes into? True when nothing is there, or
    the folder's manifest says stiffopt wrote a file of that name; a file, link or folder
    stiffopt did not write is never overwritten. The manifest itself is never a target.

    Raises:
        OutputError: the folder's manifest is damaged or a link.
    """
    p = Path(path)
    if p.name == MANIFEST_NAME:
        return False
    if not os.path.lexists(p):
        return True
    return p.name in _read_manifest(p.parent)


def check_may_write(path: str | Path, what: str = "file") -> None:
    """:func:`may_write`, or a one-line :class:`OutputError` naming the file.

    Raises:
        OutputError: a file stiffopt did not write is at ``path``.
    """
    if not may_write(path):
        p = Path(path)
        kind = ("is a symbolic link" if p.is_symlink() else "is a folder" if p.is_dir() else "exists")
        raise OutputError(f"{what} {_short(path)!r} {kind} and was not written by stiffopt; "
                          f"stiffopt never overwrites it (move it away, or choose another folder)")


def claim(path: str | Path, what: str = "file") -> None:
    """Check :func:`may_write` and record ``path``'s name in its folder's manifest (before the
    file is written: a crash never leaves a file of ours unlisted), under a lock on the folder.

    Raises:
        OutputError: a file stiffopt did not write is at ``path``, or the manifest cannot be
            written.
    """
    p = Path(path)
    folder = p.parent
    with _folder_lock(folder):
        check_may_write(p, what)
        names = _read_manifest(folder)
        if p.name in names:
            return
        names.add(p.name)
        write_bytes(folder / MANIFEST_NAME, json.dumps(
            {"app": _MANIFEST_APP, "about": "files stiffopt wrote in this folder (it never "
             "overwrites others)", "files": sorted(names)}, indent=1).encode("utf-8"))


def adopt(folder: str | Path, names: list[str]) -> None:
    """Record ``names`` (existing files in ``folder``) in its manifest as stiffopt's, for a
    folder stiffopt wrote before manifests existed; a no-op when the folder has a manifest.
    Callers must know the files are stiffopt's (e.g. a stiffopt store beside them).

    Raises:
        OutputError: the manifest cannot be written.
    """
    d = Path(folder)
    with _folder_lock(d):
        if os.path.lexists(d / MANIFEST_NAME):
            return
        write_bytes(d / MANIFEST_NAME, json.dumps(
            {"app": _MANIFEST_APP, "about": "files stiffopt wrote in this folder (it never "
             "overwrites others)", "files": sorted(set(names))}, indent=1).encode("utf-8"))


def foreign_files(folder: str | Path) -> list[str]:
    """Names in ``folder`` (sorted) that stiffopt did not write there (``[]`` for a missing
    folder); the manifest itself is not listed.

    Raises:
        OutputError: the folder cannot be listed, or its manifest is damaged.
    """
    d = Path(folder)
    try:
        names = sorted(os.listdir(d))
    except FileNotFoundError:
        return []
    except OSError as exc:
        raise output_error(d, exc, "list") from None
    if not names:
        return []
    ours = _read_manifest(d)
    return [n for n in names if n != MANIFEST_NAME and n not in ours and not _TEMPORARY.match(n)]


def listing(names: list[str], limit: int = 4) -> str:
    """``'a', 'b', 'c' and 5 more``: a few names for a one-line message."""
    shown = ", ".join(repr(_short(n, 60)) for n in names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def _unlink(p: Path) -> None:
    with contextlib.suppress(OSError):
        os.unlink(p)


# ---------------------------------------------------------------------------------- reading
def check_input_file(path: str | Path, what: str, *, max_bytes: int | None = None) -> Path:
    """``path`` as a readable regular file, or a one-line :class:`FileFormatError`: missing, a
    folder, a FIFO/device/socket, or larger than ``max_bytes``."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise FileFormatError(f"{what} {_short(p)!r} does not exist") from None
    except OSError as exc:
        raise FileFormatError(f"{what} {_short(p)!r} cannot be read: {os_reason(exc)}") from None
    if stat.S_ISDIR(st.st_mode):
        raise FileFormatError(f"{what} {_short(p)!r} is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        kind = ("a FIFO" if stat.S_ISFIFO(st.st_mode) else "a device" if
                (stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)) else
                "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
        raise FileFormatError(f"{what} {_short(p)!r} is {kind}, not a regular file")
    if max_bytes is not None and st.st_size > max_bytes:
        raise FileFormatError(f"{what} {_short(p)!r} is {st.st_size} bytes, more than the limit "
                              f"of {max_bytes} bytes")
    return p


# ---------------------------------------------------------------------------------- input record
_RECORDS: list[dict[str, str]] = []


@contextlib.contextmanager
def record_inputs() -> Iterator[dict[str, str]]:
    """Collect ``{resolved path: sha256}`` of every input reported with :func:`note_input` (and
    ``{"plugin <kind> <name>": "dist version"}`` from :func:`note_version`) inside the block."""
    rec: dict[str, str] = {}
    _RECORDS.append(rec)
    try:
        yield rec
    finally:
        _RECORDS.remove(rec)


def file_sha256(path: str | Path) -> str:
    """SHA-256 hex digest of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def note_input(path: str | Path, data: bytes | None = None) -> None:
    """Report that an input file was read (its bytes ``data`` if at hand). A no-op unless a
    :func:`record_inputs` block is active."""
    if not _RECORDS:
        return
    p = str(Path(path).resolve())
    try:
        digest = hashlib.sha256(data).hexdigest() if data is not None else file_sha256(p)
    except OSError:
        return  # the loader reports the unreadable file itself
    for rec in _RECORDS:
        rec[p] = digest


def recording() -> bool:
    """True inside a :func:`record_inputs` block."""
    return bool(_RECORDS)


def note_version(key: str, version: str) -> None:
    """Report the version of something a computation used (e.g. a plugin's distribution)."""
    for rec in _RECORDS:
        rec[key] = version


# ---------------------------------------------------------------------------------- native stderr
class NativeMessageWarning(UserWarning):
    """A native library (urdfdom, assimp, Pinocchio's C++) printed a message while reading a file
    that was nevertheless read."""


class NativeOutput:
    """What native code wrote to file descriptor 2 inside :func:`native_stderr`."""

    def __init__(self) -> None:
        self.text = ""

    def lines(self) -> list[str]:
        import re

        clean = re.sub(r"\x1b\[[0-9;]*[A-Za-z]", "", self.text)  # colour codes
        clean = "".join(c if c.isprintable() or c == "\n" else " " for c in clean)
        return [" ".join(ln.split()) for ln in clean.splitlines() if ln.strip()]

    def summary(self, limit: int = 300) -> str:
        """The messages on one line (the first few, clipped)."""
        lines = self.lines()
        text = "; ".join(lines[:4]) + (f"; ... ({len(lines)} lines)" if len(lines) > 4 else "")
        return text if len(text) <= limit else text[:limit - 3] + "..."

    def folded(self) -> str:
        """``" (native: ...)"`` for an error line, or "" when nothing was printed."""
        s = self.summary()
        return f" (native: {s})" if s else ""

    def warn(self, path: str | Path, stacklevel: int = 3) -> None:
        """One :class:`NativeMessageWarning` naming the file, when anything was printed."""
        import warnings

        s = self.summary()
        if s:
            warnings.warn(f"{Path(path).name}: {s}", NativeMessageWarning, stacklevel=stacklevel)


_NATIVE_LOCK = __import__("threading").Lock()


@contextlib.contextmanager
def native_stderr() -> Iterator[NativeOutput]:
    """Capture what native code (C/C++ ``stderr``, ``std::cerr``) writes to file descriptor 2
    inside the block, so that urdfdom's ``Error: ...`` lines become part of one error line
    instead of appearing before it. The text is in the yielded :class:`NativeOutput` once the
    block has ended (also when it raised). Python's own ``sys.stderr`` is flushed first and is
    captured too while the block runs (one thread at a time holds the descriptor)."""
    import sys
    import tempfile

    out = NativeOutput()
    with _NATIVE_LOCK:
        try:
            sys.stderr.flush()
        except (AttributeError, OSError, ValueError):
            pass
        try:
            saved = os.dup(2)
        except OSError:  # no descriptor 2 (a daemon): nothing to capture
            yield out
            return
        tmp = tempfile.TemporaryFile()
        try:
            os.dup2(tmp.fileno(), 2)
            try:
                yield out
            finally:
                try:
                    sys.stderr.flush()
                except (AttributeError, OSError, ValueError):
                    pass
                os.dup2(saved, 2)
                tmp.seek(0)
                out.text = tmp.read(1 << 16).decode("utf-8", errors="replace")
        finally:
            os.close(saved)
            tmp.close()
