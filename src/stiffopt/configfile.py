"""Configuration files: the schema base, the one loader, YAML reading and one-line errors.

Shared by the task files of ``stiffopt optimise`` (:mod:`stiffopt.config`), the path files of
``stiffopt path`` (:mod:`stiffopt.path.spec`) and the study files of ``stiffopt study``
(:mod:`stiffopt.study.config`). YAML is always read with ``yaml.safe_load``.

- :class:`Spec`: the base of every schema (unknown keys refused, frozen, no inf/NaN).
- :class:`Options`: a schema that Python code also builds from keywords
  (``SearchOptions(starts=64)``, ``Stroke(depth=5e-3)``): a bad value raises
  :class:`~stiffopt.errors.InputError` naming the field, the value and what is valid.
- :class:`ConfigFile`: a validated file (``spec``, ``base_dir``, ``source``, ``name``) with the one
  loader :meth:`ConfigFile.load` / :meth:`ConfigFile.from_dict` the task, path and study files share.
"""

from __future__ import annotations

import difflib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, ClassVar, Generic, TypeVar, Union

from pydantic import BaseModel, ConfigDict, ValidationError

from .errors import ConfigError, FileFormatError, InputError
from .fileio import check_input_file, note_input

__all__ = ["Spec", "Options", "ConfigFile", "validate_mapping", "resolve_path", "read_yaml_file", "safe_load",
           "format_validation_error", "MAX_DEPTH", "MAX_YAML_BYTES", "MAX_INT_DIGITS"]

#: YAML limits: nesting depth, file size, digits of an integer (a 64-bit seed has 20)
MAX_DEPTH = 64
MAX_YAML_BYTES = 16 * 1024 * 1024
MAX_INT_DIGITS = 40


def _loader():
    import yaml

    class GuardedLoader(yaml.SafeLoader):
        """``yaml.SafeLoader`` that refuses duplicate keys, nesting deeper than :data:`MAX_DEPTH`
        and integers of more than :data:`MAX_INT_DIGITS` digits (one-line errors with the line)."""

        _depth = 0

        def compose_node(self, parent, index):
            self._depth += 1
            try:
                if self._depth > MAX_DEPTH:
                    raise yaml.composer.ComposerError(
                        None, None, f"nested more than {MAX_DEPTH} levels deep", self.peek_event().start_mark)
                return super().compose_node(parent, index)
            finally:
                self._depth -= 1

        def construct_mapping(self, node, deep=False):
            if isinstance(node, yaml.MappingNode):
                seen: dict = {}
                for key_node, _ in node.value:
                    if key_node.tag == "tag:yaml.org,2002:merge":
                        continue
                    key = self.construct_object(key_node, deep=True)
                    try:
                        first = seen.get(key)
                    except TypeError:
                        continue  # an unhashable key: SafeLoader reports it
                    if first is not None:
                        shown = repr(key) if len(repr(key)) <= 60 else repr(key)[:57] + "..."
                        raise yaml.constructor.ConstructorError(
                            None, None, f"duplicate key {shown} (first given at line {first})",
                            key_node.start_mark)
                    seen[key] = key_node.start_mark.line + 1
            return super().construct_mapping(node, deep)

        def construct_yaml_int(self, node):
            text = str(node.value)
            digits = sum(c.isdigit() for c in text)
            if digits > MAX_INT_DIGITS:
                raise yaml.constructor.ConstructorError(
                    None, None, f"an integer of {digits} digits is too large (at most "
                                f"{MAX_INT_DIGITS})", node.start_mark)
            return super().construct_yaml_int(node)

    GuardedLoader.add_constructor("tag:yaml.org,2002:int", GuardedLoader.construct_yaml_int)
    return GuardedLoader


def safe_load(text: str, what: str, bad_yaml: str | None = None) -> Any:
    """``yaml.safe_load`` with the limits of the guarded loader; errors are one line
    ``WHAT: malformed YAML at line L, column C: PROBLEM``.

    Raises:
        FileFormatError: malformed YAML, a duplicate key, nesting or an integer beyond the limits.
    """
    import yaml

    try:
        return yaml.load(text, Loader=_loader())  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        head = bad_yaml if bad_yaml is not None else f"{what}: malformed YAML"
        raise FileFormatError(f"{head}{where}: {problem}") from None
    except RecursionError:
        raise FileFormatError(f"{what}: nested too deeply (at most {MAX_DEPTH} levels)") from None


def read_yaml_file(path: str | Path, what: str, bad_yaml: str | None = None) -> Any:
    """The data of a YAML file, with one-line errors for the ways a file can be unusable.

    Args:
        path: the file.
        what: how the messages name it (e.g. ``"task file"``, ``"study config"``).
        bad_yaml: the head of the message for malformed YAML (default ``"NAME: malformed YAML"``).

    Raises:
        FileFormatError: missing, a folder/FIFO/device, larger than :data:`MAX_YAML_BYTES`,
            binary, not UTF-8, malformed YAML (with line and column), a duplicate key, nested
            deeper than :data:`MAX_DEPTH`, empty.
    """
    p = check_input_file(path, what, max_bytes=MAX_YAML_BYTES)
    raw = p.read_bytes()
    note_input(p, raw)
    if b"\x00" in raw:
        raise FileFormatError(f"{p.name}: is a binary file, not a YAML {what}")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise FileFormatError(f"{p.name}: is not UTF-8 text") from None
    data = safe_load(text, p.name, bad_yaml)
    if data is None:
        raise FileFormatError(f"{p.name}: is empty")
    return data


def _loc_str(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _unwrap(tp: Any) -> list[Any]:
    """The model classes an annotation may hold (through Optional/Union/list/Annotated)."""
    origin = typing.get_origin(tp)
    if origin is Annotated:
        return _unwrap(typing.get_args(tp)[0])
    if origin in (Union, types.UnionType, list, tuple, dict):
        out: list[Any] = []
        for a in typing.get_args(tp):
            out += _unwrap(a)
        return out
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [tp]
    return []


def _keys_at(model: type[BaseModel], loc: tuple) -> list[str] | None:
    """Valid keys of the mapping at ``loc`` inside ``model`` (None when unknown)."""
    candidates: list[type[BaseModel]] = [model]
    for part in loc:
        if isinstance(part, int):
            continue
        nxt: list[type[BaseModel]] = []
        for m in candidates:
            if part in m.model_fields:
                nxt += _unwrap(m.model_fields[part].annotation)
            else:  # a discriminated-union tag (e.g. 'workpiece') or a pydantic branch name
                tag = [m] if _tag_of(m) == part or m.__name__ == part else []
                nxt += tag
        if not nxt:
            return None
        # a tag step keeps the same model; collapse duplicates
        candidates = list(dict.fromkeys(nxt))
    keys: list[str] = []
    for m in candidates:
        keys += [k for k in m.model_fields if k not in keys]
    return keys


def _tag_of(m: type[BaseModel]) -> str | None:
    f = m.model_fields.get("type")
    if f is None:
        return None
    args = typing.get_args(f.annotation)
    return args[0] if len(args) == 1 and isinstance(args[0], str) else None


def format_validation_error(exc: ValidationError, model: type[BaseModel],
                            union_tags: typing.Iterable[str] = (), union_kind: str = "type") -> str:
    """One line for the first error of a pydantic ``ValidationError``: field path, problem and, for
    an unknown key, close matches among the valid keys (difflib).

    ``union_tags`` are the ``type`` values of discriminated unions in ``model`` (e.g. the target
    kinds of a study); pydantic puts them into error paths and they are left out of the message.
    ``union_kind`` names them in the message for an unknown tag (e.g. ``"target type"``).
    """
    errors = exc.errors()
    # an unknown key usually explains the rest (e.g. a misspelt required key): report it first
    err = next((e for e in errors if e.get("type") == "extra_forbidden"), errors[0])
    loc = tuple(err.get("loc", ()))
    # drop pydantic's union-branch names from the path shown to the user
    tags = set(union_tags)
    shown = tuple(p for i, p in enumerate(loc)
                  if not (isinstance(p, str) and i < len(loc) - 1
                          and (p[:1].isupper() or (p in tags and i > 0 and isinstance(loc[i - 1], int)))))
    path = _loc_str(shown) or "(top level)"
    kind = err.get("type", "")
    more = f" (and {len(exc.errors()) - 1} more errors)" if len(exc.errors()) > 1 else ""
    if kind == "extra_forbidden":
        key = str(loc[-1])
        valid = _keys_at(model, loc[:-1]) or []
        close = difflib.get_close_matches(key, valid, n=3, cutoff=0.5)
        msg = f"{path}: unknown key"
        if close:
            msg += "; did you mean " + " or ".join(repr(c) for c in close) + "?"
        if valid:
            msg += f" (valid: {', '.join(valid)})"
        return msg + more
    if kind == "union_tag_invalid":
        ctx = err.get("ctx", {})
        tag = ctx.get("tag")
        expected = str(ctx.get("expected_tags", "")).replace("'", "")
        choices = [t.strip() for t in expected.split(",") if t.strip()]
        close = difflib.get_close_matches(str(tag), choices, n=2, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        return f"{path}.type: unknown {union_kind} {tag!r}{hint} (valid: {', '.join(choices)})" + more
    if kind == "missing":
        return f"{path}: required key is missing" + more
    text = str(err.get("msg", "invalid value"))
    for prefix in ("Value error, ", "Assertion failed, "):
        if text.startswith(prefix):
            text = text[len(prefix):]
    text = text.splitlines()[0] if text else "invalid value"
    if kind in ("value_error", "assertion_error"):
        if not shown or text.startswith(path + ".") or text.startswith(path + ":"):
            return text + more
        return f"{path}: {text}" + more
    value = err.get("input")
    vtxt = repr(value)
    if len(vtxt) > 60:
        vtxt = vtxt[:57] + "..."
    return f"{path}: {text} (got {vtxt})" + more


# ---------------------------------------------------------------------- schemas and the loader
class Spec(BaseModel):
    """The base of every configuration schema: unknown keys are refused (with close matches in
    the message, :func:`format_validation_error`), values are frozen, inf and NaN are refused."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class _OptionsMeta(type(BaseModel)):
    """Calling an :class:`Options` class from Python turns a validation error into an
    :class:`~stiffopt.errors.InputError`. (The metaclass, not ``__init__``: a model with its own
    ``__init__`` is validated through it inside other models too, and there a file's error must
    keep its field path, e.g. ``search.starts``.)"""

    def __call__(cls, *args: Any, **kwargs: Any):
        try:
            return super().__call__(*args, **kwargs)
        except ValidationError as exc:
            raise InputError(options_error(exc, cls)) from None


class Options(Spec, metaclass=_OptionsMeta):
    """A schema Python code also builds from keywords (``SearchOptions(starts=64)``).

    The bounds are the schema's own (written once, in the field annotations); a bad keyword
    raises :class:`~stiffopt.errors.InputError` with one line naming the field, the value and what
    is valid, e.g. ``search option starts: Input should be greater than or equal to 1 (got 0)``;
    inside a file the same value is the file's :class:`~stiffopt.errors.ConfigError`
    (``drill.yaml: search.starts: ...``). Subclasses set ``_label`` (how the message names the
    options) and ``_joiner`` (between the label and the field: ``" "`` or ``"."``)."""

    _label: ClassVar[str] = "option"
    _joiner: ClassVar[str] = " "

    def replace(self, **changes: Any):
        """A copy with ``changes`` applied, validated like the constructor (unlike pydantic's
        ``model_copy(update=...)``, which does not validate)."""
        return type(self)(**{**{k: getattr(self, k) for k in type(self).model_fields}, **changes})


def options_error(exc: ValidationError, model: type[Options]) -> str:
    """The one-line message of an :class:`Options` validation error."""
    msg = format_validation_error(exc, model)
    err = next((e for e in exc.errors() if e.get("type") == "extra_forbidden"), exc.errors()[0])
    if not err.get("loc"):  # a check of several fields (a model validator): no field path
        return f"{model._label}: {msg}"
    return f"{model._label}{model._joiner}{msg}"


S = TypeVar("S", bound=BaseModel)


def resolve_path(path: str | Path, base_dir: str | Path | None) -> Path:
    """``path`` (``~`` expanded) resolved against ``base_dir`` when relative (a config file's
    relative paths name files next to it)."""
    p = Path(path).expanduser()
    if not p.is_absolute() and base_dir is not None:
        p = Path(base_dir) / p
    return p


def validate_mapping(schema: type[S], data: Any, name: str, what: str, union_tags: typing.Iterable[str] = (),
                     union_kind: str = "type") -> S:
    """``schema.model_validate(data)`` with one-line errors prefixed with ``name``.

    Raises:
        ConfigError: ``data`` is not a mapping, or violates the schema (the field path, the value
            and what is valid; :func:`format_validation_error`).
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{name}: a {what} must be a mapping of keys, got {type(data).__name__}")
    try:
        return schema.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{name}: {format_validation_error(exc, schema, union_tags, union_kind)}") from None


@dataclass
class ConfigFile(Generic[S]):
    """A validated configuration file and the folder its relative paths are resolved against.

    Subclasses name their schema (``schema``), how messages call the file (``what``, e.g.
    ``"task file"``) and the tags of discriminated unions in it (``union_tags``, ``union_kind``);
    :meth:`load` and :meth:`from_dict` are then the file's loader.

    Attributes:
        spec: the validated schema instance.
        base_dir: the folder relative paths are resolved against (made absolute).
        source: the file read (None for a mapping).
        name: the prefix of error messages (the file name).
    """

    spec: S
    base_dir: Path
    source: Path | None = None
    name: str = field(default="config file")

    schema: ClassVar[type[BaseModel]]
    what: ClassVar[str] = "config file"
    #: the ``type`` tags of the discriminated unions in the schema: a tuple, or a function returning
    #: them (a registry's names, read when a file is validated: plugins included)
    union_tags: ClassVar[tuple[str, ...] | typing.Callable[[], typing.Iterable[str]]] = ()
    union_kind: ClassVar[str] = "type"

    def __post_init__(self) -> None:
        self.base_dir = Path(self.base_dir).resolve()

    @classmethod
    def from_dict(cls, data: Any, *, base_dir: str | Path = ".", name: str | None = None):
        """Validate a mapping; ``name`` (default :attr:`what`) prefixes error messages.

        Raises:
            ConfigError: not a mapping, or a schema violation (one line with the field path).
        """
        name = cls.what if name is None else name
        tags = cls.union_tags() if callable(cls.union_tags) else cls.union_tags
        spec = validate_mapping(cls.schema, data, name, cls.what, tags, cls.union_kind)
        return cls(spec, Path(base_dir), None, name)

    @classmethod
    def load(cls, path: str | Path):
        """Read a YAML file (``yaml.safe_load``, :func:`read_yaml_file`) and validate it; relative
        paths in it are resolved against its folder.

        Raises:
            FileFormatError: missing, empty, binary or malformed YAML.
            ConfigError: schema violations (one line with the field path and suggestions).
        """
        p = Path(path)
        out = cls.from_dict(read_yaml_file(p, cls.what), base_dir=p.parent, name=p.name)
        out.source = p
        return out
