"""xacro expansion as data, not code: the child process that expands one xacro file.

:func:`stiffopt.description.expand_xacro` runs this file as a script (``python -I``, an empty
environment) and sends it one JSON request on stdin; it answers with one JSON line on stdout.
It uses the ``xacro`` package for parsing, macros, properties, includes and ``$(...)``
substitutions, but replaces every place where xacro evaluates text as Python:

* ``${...}`` expressions, ``!degrees``-style YAML units and ``$(eval ...)`` go through
  :func:`safe_eval`, a whitelist evaluator over the expression's syntax tree: literals (numbers,
  strings, booleans, None, lists, tuples), names bound to properties and macro parameters,
  arithmetic, comparisons, ``and``/``or``/``not``, ``a if c else b``, subscripts and slices of
  strings, lists and YAML data, ``'%s' % x`` formatting (simple directives only), calls to the
  allowed functions (math, ``len``, ``str``, ``int``, ``float``, ``min``, ``max``, ``round``,
  ``abs``, ``xacro.load_yaml``, ``xacro.arg``, ...) and a few string methods (``split``,
  ``strip``, ``replace``, ``join``, ...). Attribute access is never Python's ``getattr``: ``a.b``
  is only a namespace entry (``math.pi``, ``xacro.arg``, an include's ``ns``), a YAML key, or an
  allowed method. No comprehension, lambda, f-string, ``str.format``, ``__dunder__`` name,
  ``python.type``/``vars``/..., assignment or import exists in it. Sizes are bounded: integers
  to :data:`MAX_INT_BITS` bits (``9**9**9`` is refused before it is computed), strings to
  :data:`MAX_STR` characters, lists to :data:`MAX_SEQ` items.
* ``xacro:include`` and ``load_yaml`` read only files inside the allowed folders (the
  description's folder and its package folders, resolved: no ``..`` or symbolic link leads out),
  each at most ``max_file_bytes`` and nested at most ``max_depth`` elements deep.
* ``$(env NAME)``, ``$(optenv NAME ...)`` (and ``env()``/``optenv()`` in ``$(eval)``) answer only
  for the names the request allows, from the values the request carries (the process has no
  environment); the names read are reported back so that the caller can record their values.
* at most ``max_macros`` macro calls (a macro bomb is refused in seconds); the caller adds a
  wall-clock timeout and CPU/memory rlimits set here before any input is read.

This file imports only the standard library, ``xacro`` and ``yaml``: it must run without the
stiffopt package (``-I`` keeps the worktree off ``sys.path``).
"""

from __future__ import annotations

import ast
import json
import math
import operator
import os
import re
import sys

#: largest integer (bits) an expression may produce
MAX_INT_BITS = 4096
#: longest string (characters) an expression may produce
MAX_STR = 1_000_000
#: longest list an expression may produce
MAX_SEQ = 1_000_000


class Refused(Exception):
    """An expression or file the sandbox does not allow (a one-line reason)."""


class LimitHit(Exception):
    """A size limit of the request was reached (a one-line reason)."""


# ---------------------------------------------------------------------------------- values
class Namespace:
    """A fixed namespace of allowed functions and constants (``math``, ``xacro``, ``python``)."""

    def __init__(self, name: str, items: dict):
        self.name = name
        self.items = dict(items)

    def get(self, key: str):
        try:
            return self.items[key]
        except KeyError:
            raise Refused(f"'{self.name}.{key}' is not available in a xacro expression") from None

    def __repr__(self) -> str:  # str() of a namespace shows no Python object
        return f"<{self.name}>"

    __str__ = __repr__


class _Method:
    """An allowed method bound to a value (``'a b'.split``)."""

    __slots__ = ("fn", "obj", "name")

    def __init__(self, fn, obj, name):
        self.fn, self.obj, self.name = fn, obj, name

    def __call__(self, *args, **kwargs):
        return self.fn(self.obj, *args, **kwargs)

    def __repr__(self) -> str:
        return f"<method {self.name}>"


def _bits_ok(v: int) -> int:
    if v.bit_length() > MAX_INT_BITS:
        raise Refused(f"an integer of more than {MAX_INT_BITS} bits (the size of numbers in a xacro "
                      "expression is limited)")
    return v


def _check(v):
    """Refuse a value that is too large or of a kind an expression may not hold."""
    if isinstance(v, bool) or v is None or isinstance(v, float):
        return v
    if isinstance(v, int):
        return _bits_ok(v)
    if isinstance(v, str):
        if len(v) > MAX_STR:
            raise Refused(f"a string of more than {MAX_STR} characters")
        return v
    if isinstance(v, (list, tuple)):
        if len(v) > MAX_SEQ:
            raise Refused(f"a list of more than {MAX_SEQ} items")
        return v
    if isinstance(v, complex):
        raise Refused("a complex number (e.g. a negative number to a fractional power)")
    return v


def _walk_bounded(v, what: str = "a value"):
    """Refuse a nested list/dict (e.g. YAML aliases of aliases) with more than :data:`MAX_SEQ`
    items in all, before ``str()`` of it would run for hours."""
    stack, n = [v], 0
    while stack:
        x = stack.pop()
        if isinstance(x, dict):
            n += len(x)
            stack.extend(x.values())
        elif isinstance(x, (list, tuple)):
            n += len(x)
            stack.extend(x)
        if n > MAX_SEQ:
            raise Refused(f"{what} with more than {MAX_SEQ} nested items")
    return v


def _seq_len(v) -> int:
    return len(v) if isinstance(v, (str, list, tuple)) else 0


# ---------------------------------------------------------------------------------- operators
def _pow(a, b):
    if isinstance(a, int) and isinstance(b, int) and b > 0 and abs(a) > 1:
        if b * math.log2(abs(a)) > MAX_INT_BITS:
            raise Refused(f"{a} ** {b} is larger than {MAX_INT_BITS} bits (the size of numbers in a "
                          "xacro expression is limited)")
    return a ** b


def _mul(a, b):
    for s, n in ((a, b), (b, a)):
        if isinstance(s, (str, list, tuple)) and isinstance(n, int):
            if len(s) * max(n, 0) > (MAX_STR if isinstance(s, str) else MAX_SEQ):
                raise Refused("a repeated string or list longer than the limit")
    return a * b


def _add(a, b):
    if isinstance(a, (str, list, tuple)) and _seq_len(a) + _seq_len(b) > MAX_STR:
        raise Refused("a joined string or list longer than the limit")
    return a + b


_FORMAT = re.compile(r"%(?:\([^()]{0,100}\))?[-+ #0]*(\d*)(?:\.(\d*))?([diouxXeEfFgGcrsa%])")


def _mod(a, b):
    if isinstance(a, str):  # printf-style formatting: simple directives, small widths
        for m in _FORMAT.finditer(a):
            for w in m.group(1), m.group(2):
                if w and int(w) > 1000:
                    raise Refused("a '%' format width or precision above 1000")
        if "*" in a:
            raise Refused("'*' in a '%' format")
        if len(a) > MAX_STR:
            raise Refused(f"a string of more than {MAX_STR} characters")
        _walk_bounded(b)
    return a % b


_BINOPS = {
    ast.Add: _add, ast.Sub: operator.sub, ast.Mult: _mul, ast.Div: operator.truediv,
    ast.FloorDiv: operator.floordiv, ast.Mod: _mod, ast.Pow: _pow,
}
_UNARY = {ast.USub: operator.neg, ast.UAdd: operator.pos, ast.Not: operator.not_}
_COMPARE = {
    ast.Eq: operator.eq, ast.NotEq: operator.ne, ast.Lt: operator.lt, ast.LtE: operator.le,
    ast.Gt: operator.gt, ast.GtE: operator.ge, ast.Is: operator.is_, ast.IsNot: operator.is_not,
    ast.In: lambda a, b: a in b, ast.NotIn: lambda a, b: a not in b,
}


# ---------------------------------------------------------------------------------- functions
def _seq_arg(x):
    if isinstance(x, (str, list, tuple, dict)):
        if len(x) > MAX_SEQ:
            raise Refused(f"a list of more than {MAX_SEQ} items")
        return x
    raise Refused(f"{_kind(x)} is not a string or a list")


def _kind(x) -> str:
    if isinstance(x, (Namespace, _Method)) or callable(x):
        return "a function or namespace"
    return f"a value of type {type(x).__name__}"


def _plain(x):
    """Arguments of allowed functions: values, never functions or namespaces."""
    if isinstance(x, (Namespace, _Method)) or callable(x):
        raise Refused("a function or namespace cannot be an argument")
    return x


def _f_str(x=""):
    return str(_walk_bounded(_plain(x)))


def _f_int(x=0, base=None):
    _plain(x)
    return int(x) if base is None else int(x, base)


def _f_float(x=0.0):
    return float(_plain(x))


def _f_bool(x=False):
    return bool(_plain(x))


def _f_len(x):
    return len(_seq_arg(x))


def _f_list(x=()):
    return list(_seq_arg(x))


def _f_tuple(x=()):
    return tuple(_seq_arg(x))


def _f_sorted(x, reverse=False):
    return sorted(_seq_arg(x), reverse=bool(reverse))


def _f_sum(x, start=0):
    return sum(_seq_arg(x), start)


def _f_minmax(fn):
    def f(*args):
        for a in args:
            _plain(a)
        if len(args) == 1:
            _seq_arg(args[0])
        return fn(*args)
    f.__name__ = fn.__name__
    return f


def _f_round(x, n=None):
    _plain(x)
    return round(x) if n is None else round(x, max(min(int(n), 400), -400))


def _f_abs(x):
    return abs(_plain(x))


def _f_range(*args):
    r = range(*[int(_plain(a)) for a in args])
    if len(r) > MAX_SEQ:
        raise Refused(f"range() of more than {MAX_SEQ} items")
    return list(r)


def _f_any(x):
    return any(_seq_arg(x))


def _f_all(x):
    return all(_seq_arg(x))


def _f_map(fn, x):
    if fn not in _ALLOWED_FUNCTIONS:
        raise Refused("map() takes one of the allowed functions (e.g. float)")
    return [_check(fn(v)) for v in _seq_arg(x)]


def _math(name):
    fn = getattr(math, name)

    def f(*args):
        for a in args:
            if isinstance(a, bool) or not isinstance(a, (int, float)):
                raise Refused(f"math.{name}() takes numbers")
        return fn(*args)
    f.__name__ = name
    return f


_MATH_FUNCTIONS = ("acos", "acosh", "asin", "asinh", "atan", "atan2", "atanh", "ceil", "copysign",
                   "cos", "cosh", "degrees", "erf", "erfc", "exp", "expm1", "fabs", "floor", "fmod",
                   "frexp", "gamma", "gcd", "hypot", "isclose", "isfinite", "isinf", "isnan", "ldexp",
                   "lgamma", "log", "log10", "log1p", "log2", "modf", "pow", "radians", "remainder",
                   "sin", "sinh", "sqrt", "tan", "tanh", "trunc", "dist")
_MATH_CONSTANTS = {"pi": math.pi, "e": math.e, "tau": math.tau, "inf": math.inf, "nan": math.nan}


def _str_method(name):
    fn = getattr(str, name)

    def m(s, *args, **kwargs):
        for a in (*args, *kwargs.values()):
            _plain(a)
        if name == "replace" and len(args) >= 2 and isinstance(args[0], str) and isinstance(args[1], str):
            n = (len(s) + 1) if args[0] == "" else s.count(args[0])
            if len(s) + n * (len(args[1]) - len(args[0])) > MAX_STR:
                raise Refused("str.replace() result longer than the limit")
        if name == "join" and args:
            parts = _seq_arg(args[0])
            if sum(_seq_len(p) for p in parts) + len(s) * len(parts) > MAX_STR:
                raise Refused("str.join() result longer than the limit")
        return fn(s, *args, **kwargs)
    return m


_STR_METHODS = {n: _str_method(n) for n in (
    "split", "rsplit", "strip", "lstrip", "rstrip", "lower", "upper", "startswith", "endswith",
    "replace", "join", "find", "rfind", "count", "isdigit", "isalpha", "isalnum", "isnumeric",
    "isspace", "title", "capitalize", "splitlines", "partition", "rpartition")}
_LIST_METHODS = {"index": lambda v, x, *a: v.index(_plain(x), *a), "count": lambda v, x: v.count(_plain(x))}
_DICT_METHODS = {"keys": lambda d: list(d.keys()), "values": lambda d: list(d.values()),
                 "items": lambda d: [tuple(kv) for kv in d.items()], "get": lambda d, k, default=None: d.get(k, default)}


def _tokenize(s, sep=",; ", skip_empty=True):
    parts = re.split("[" + "".join(re.escape(c) for c in str(sep)) + "]", str(s))
    return [p for p in parts if p] if skip_empty else parts


def _quiet(*args, **kwargs):
    """xacro.message/warning/error: collected, not printed (the caller warns)."""
    MESSAGES.append(" ".join(str(a) for a in args))
    return ""


MESSAGES: list[str] = []
#: the environment variables read so far (an error message then withholds its details)
ENV_READ: list[str] = []

#: filled by :func:`_install`
_ALLOWED_FUNCTIONS: set = set()
_TABLE: list = []
_GLOBALS: dict = {}


# ---------------------------------------------------------------------------------- evaluator
def safe_eval(expr, symbols, locals=None):
    """Evaluate a xacro ``${...}`` expression over ``symbols`` (a xacro Table or a dict).

    Raises:
        Refused: syntax outside the whitelist, a refused name or attribute, too large a value.
        NameError, TypeError, ValueError, ...: as Python would for the allowed operations.
    """
    text = str(expr).strip()
    if len(text) > MAX_STR:
        raise Refused("an expression longer than the limit")
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError:
        raise
    except (ValueError, MemoryError, RecursionError) as exc:
        raise Refused(f"expression cannot be parsed ({type(exc).__name__})") from None
    return _walk_bounded(_Eval(symbols, locals).run(tree.body), "a result")  # xacro str()s it


class _Eval:
    def __init__(self, symbols, locals=None):
        self.symbols = symbols
        self.locals = locals or {}
        self.depth = 0

    def run(self, node):
        self.depth += 1
        if self.depth > 100:
            raise Refused("an expression nested more than 100 levels deep")
        try:
            meth = getattr(self, "e_" + type(node).__name__, None)
            if meth is None:
                raise Refused(f"{_SYNTAX.get(type(node).__name__, type(node).__name__)} is not allowed "
                              "in a xacro expression (only arithmetic, comparisons, properties and "
                              "the documented functions)")
            return _check(meth(node))
        finally:
            self.depth -= 1

    # literals
    def e_Constant(self, n):
        v = n.value
        if isinstance(v, bool) or v is None or isinstance(v, (int, float, str)):
            return v
        raise Refused(f"a literal of type {type(v).__name__} is not allowed")

    def e_List(self, n):
        return [self.run(e) for e in n.elts]

    def e_Tuple(self, n):
        return tuple(self.run(e) for e in n.elts)

    # names
    def e_Name(self, n):
        name = n.id
        if name.startswith("__"):
            raise Refused(f"name {name!r}: names starting with '__' are not allowed")
        if name in self.locals:
            return self.locals[name]
        try:
            return self.symbols[name]
        except KeyError:
            raise NameError(f"name '{name}' is not defined") from None

    def e_Attribute(self, n):
        attr = n.attr
        if attr.startswith("_"):
            raise Refused(f"attribute {attr!r}: names starting with '_' are not allowed")
        base = self.run(n.value)
        return attribute(base, attr)

    # operators
    def e_BinOp(self, n):
        op = _BINOPS.get(type(n.op))
        if op is None:
            raise Refused(f"operator {type(n.op).__name__} is not allowed in a xacro expression")
        a, b = self.run(n.left), self.run(n.right)
        _operand(a), _operand(b)
        return op(a, b)

    def e_UnaryOp(self, n):
        op = _UNARY.get(type(n.op))
        if op is None:
            raise Refused(f"operator {type(n.op).__name__} is not allowed in a xacro expression")
        return op(_operand(self.run(n.operand)))

    def e_BoolOp(self, n):
        if isinstance(n.op, ast.And):
            v = True
            for e in n.values:
                v = self.run(e)
                if not v:
                    return v
            return v
        v = False
        for e in n.values:
            v = self.run(e)
            if v:
                return v
        return v

    def e_Compare(self, n):
        left = _operand(self.run(n.left))
        for op, right_node in zip(n.ops, n.comparators):
            right = _operand(self.run(right_node))
            if not _COMPARE[type(op)](left, right):
                return False
            left = right
        return True

    def e_IfExp(self, n):
        return self.run(n.body) if self.run(n.test) else self.run(n.orelse)

    def e_Subscript(self, n):
        base = self.run(n.value)
        if isinstance(n.slice, ast.Slice):
            s = n.slice
            idx = slice(*(None if x is None else self.run(x) for x in (s.lower, s.upper, s.step)))
            for x in (idx.start, idx.stop, idx.step):
                if not (x is None or (isinstance(x, int) and not isinstance(x, bool))):
                    raise Refused("slice bounds must be integers")
        else:
            idx = _operand(self.run(n.slice))
        if not isinstance(base, (str, list, tuple, dict)):
            raise Refused(f"{_kind(base)} cannot be subscripted in a xacro expression")
        return base[idx]

    def e_Call(self, n):
        fn = self.run(n.func)
        if any(isinstance(a, ast.Starred) for a in n.args) or any(k.arg is None for k in n.keywords):
            raise Refused("*args and **kwargs are not allowed in a xacro expression")
        if not (isinstance(fn, _Method) or fn in _ALLOWED_FUNCTIONS):
            raise Refused(f"{_kind(fn)} that is not one of the allowed functions cannot be called")
        args = [self.run(a) for a in n.args]
        kwargs = {k.arg: self.run(k.value) for k in n.keywords}
        for k in kwargs:
            if k.startswith("_"):
                raise Refused(f"keyword {k!r} is not allowed")
        return fn(*args, **kwargs)


_SYNTAX = {"ListComp": "a list comprehension", "SetComp": "a set comprehension",
           "DictComp": "a dict comprehension", "GeneratorExp": "a generator expression",
           "Lambda": "a lambda", "JoinedStr": "an f-string", "FormattedValue": "an f-string",
           "NamedExpr": "an assignment (:=)", "Dict": "a dict literal", "Set": "a set literal",
           "Await": "await", "Yield": "yield", "YieldFrom": "yield", "Starred": "*args"}


def _operand(v):
    if isinstance(v, (Namespace, _Method)) or callable(v):
        raise Refused("a function or namespace cannot be used as a value")
    return v


def attribute(base, attr: str):
    """``base.attr`` the xacro way, without Python's getattr."""
    if isinstance(base, Namespace):
        return base.get(attr)
    if _TABLE and isinstance(base, _TABLE[0]):  # an include's ns="...": its properties
        try:
            return base[attr]
        except KeyError:
            raise NameError(f"name '{attr}' is not defined") from None
    if isinstance(base, dict):  # YAML data (xacro's dotted access to keys)
        if attr in base:
            return base[attr]
        if attr in _DICT_METHODS:
            return _Method(_DICT_METHODS[attr], base, attr)
        raise KeyError(attr)
    if isinstance(base, str) and attr in _STR_METHODS:
        return _Method(_STR_METHODS[attr], str(base), attr)
    if isinstance(base, (list, tuple)) and attr in _LIST_METHODS:
        return _Method(_LIST_METHODS[attr], base, attr)
    raise Refused(f"attribute {attr!r} of {_kind(base)} is not available in a xacro expression")


# ---------------------------------------------------------------------------------- files
class Files:
    """Which files xacro may read, and their size and nesting limits."""

    def __init__(self, roots, max_bytes: int, max_depth: int):
        self.roots = [os.path.realpath(r) for r in roots]
        self.max_bytes = max_bytes
        self.max_depth = max_depth

    def add_root(self, d: str) -> None:
        r = os.path.realpath(d)
        if r not in self.roots:
            self.roots.append(r)

    def allowed(self, filename: str) -> bool:
        real = os.path.realpath(os.path.join(os.curdir, filename))
        return any(real == r or real.startswith(r.rstrip(os.sep) + os.sep) for r in self.roots)

    def check(self, filename: str, what: str) -> str:
        """The resolved path of ``filename`` if it may be read, else Refused."""
        real = os.path.realpath(os.path.join(os.curdir, filename))
        if not self.allowed(filename):
            raise Refused(f"{what} {filename!r} is outside the description's folder and its package "
                          "folders (xacro files may read only files there)")
        try:
            st = os.stat(real)
        except OSError as exc:
            raise Refused(f"{what} {filename!r} cannot be read: {exc.strerror}") from None
        import stat as _stat

        if not _stat.S_ISREG(st.st_mode):
            raise Refused(f"{what} {filename!r} is not a regular file")
        if st.st_size > self.max_bytes:
            raise LimitHit(f"{what} {filename!r} is {st.st_size} bytes, more than the limit of "
                           f"{self.max_bytes} bytes (raise it with --limit description_mib=N)")
        return real

    def check_depth(self, data: bytes, filename: str) -> None:
        import xml.parsers.expat

        p = xml.parsers.expat.ParserCreate()
        depth = [0]

        def start(name, attrs):
            depth[0] += 1
            if depth[0] > self.max_depth:
                raise LimitHit(f"xacro file {filename!r} nests elements more than {self.max_depth} "
                               "deep")

        def end(name):
            depth[0] -= 1

        p.StartElementHandler, p.EndElementHandler = start, end
        try:
            p.Parse(data, True)
        except xml.parsers.expat.ExpatError as exc:
            raise Refused(f"xacro file {filename!r} is not well-formed XML: "
                          f"{xml.parsers.expat.ErrorString(exc.code)} (line {exc.lineno})") from None


# ---------------------------------------------------------------------------------- install
def _install(req: dict):
    """Patch the xacro package for one expansion (this process runs only this one)."""
    import xacro
    from xacro import substitution_args as sa

    _TABLE[:] = [xacro.Table]
    files = Files(req["roots"], int(req["max_file_bytes"]), int(req["max_depth"]))
    env_allowed = dict(req.get("env") or {})  # name -> value or None (unset)
    env_read = ENV_READ
    search = [str(d) for d in req.get("search_dirs") or []]
    start = req["path"]

    def env_value(name, default=None, optional=False):
        name = str(name)
        if name not in env_allowed:
            raise Refused(f"$(env {name}) / $(optenv {name}) reads the environment; allow it with "
                          f"--xacro-env {name} (or robot.xacro_env: [{name}])")
        if name not in env_read:
            env_read.append(name)
        v = env_allowed[name]
        if v is None:
            if optional:
                return default
            raise Refused(f"environment variable {name} is not set")
        return v

    def find(pkg):
        root = _find_package(str(pkg), search, start)
        if root is None:
            raise Refused(f"$(find {pkg}) failed: package {pkg!r} not found (give --package-dir or "
                          "robot.package_dirs)")
        files.add_root(root)
        return root

    sa._eval_env = lambda name: env_value(name)
    sa._eval_optenv = lambda name, default="": env_value(name, default, optional=True)
    sa._eval_find = find
    sa._eval_dict = {}

    def subst_arg(name):
        args = xacro.substitution_args_context.setdefault("arg", {})
        return sa.convert_value(sa._eval_arg(str(name), args=args), "auto")

    subst_functions = {"true": True, "false": False, "arg": subst_arg,
                       "env": lambda name: env_value(name),
                       "optenv": lambda name, default="": env_value(name, default, optional=True),
                       "find": find}
    _ALLOWED_FUNCTIONS.update(v for v in subst_functions.values() if callable(v))

    def eval_subst(s, context):
        arg_values = context.setdefault("arg", {})

        class Args(dict):
            def __missing__(self, key):
                if key in arg_values:
                    return sa.convert_value(arg_values[key], "auto")
                raise KeyError(key)

        syms = Args(_GLOBALS)
        syms.update(subst_functions)
        return str(safe_eval(s, syms))

    sa._eval = eval_subst

    # reading files
    original_parse = xacro.parse

    def parse(inp, filename=None):
        if inp is None and filename is not None:
            import io

            real = files.check(filename, "xacro file")
            try:
                with open(real, "rb") as fh:
                    data = fh.read(files.max_bytes + 1)
            except OSError as exc:
                raise Refused(f"xacro file {filename!r} cannot be read: {exc.strerror}") from None
            files.check_depth(data, filename)
            inp = io.BytesIO(data)  # the bytes checked are the bytes parsed
        return original_parse(inp, filename)

    xacro.parse = parse

    import glob as _glob

    class _Glob:  # xacro:include filename="dir/*.xacro": the pattern must stay inside the folders
        @staticmethod
        def glob(pattern):
            found = _glob.glob(pattern)
            if any(not files.allowed(f) for f in found):
                raise Refused(f"include pattern {pattern!r} matches files outside the description's "
                              "folder and its package folders")
            return found

    xacro.glob = _Glob

    original_load_yaml = xacro.load_yaml

    def load_yaml(filename):
        if not isinstance(filename, str):
            raise Refused("load_yaml() takes a file name")
        spec = xacro.abs_filename_spec(filename)
        files.check(spec, "YAML file")
        try:
            return original_load_yaml(spec)
        except Exception as exc:
            if type(exc).__module__.startswith("yaml"):
                mark = getattr(exc, "problem_mark", None)
                where = f" (line {mark.line + 1})" if mark is not None else ""
                raise Refused(f"YAML file {filename!r} is not valid YAML{where}") from None
            raise

    def abs_filename(filename):
        return xacro.abs_filename_spec(str(_plain(filename)))

    def arg(name):
        return xacro.substitution_args_context["arg"][str(name)]

    def dotify(d):
        if not isinstance(d, dict):
            raise Refused("xacro.dotify() takes a dictionary")
        return xacro.YamlDictWrapper(d)

    def fatal(*args):
        raise xacro.XacroException(" ".join(str(a) for a in args))

    # macro calls are counted: a macro bomb is refused quickly
    calls = [0]
    max_macros = int(req["max_macros"])
    original_call = xacro.handle_macro_call

    def handle_macro_call(node, macros, symbols):
        if node.tagName.startswith("xacro:"):
            calls[0] += 1
            if calls[0] > max_macros:
                raise LimitHit(f"more than {max_macros} macro calls (a macro that expands without "
                               "end?); raise the limit with --limit joints=N")
        return original_call(node, macros, symbols)

    xacro.handle_macro_call = handle_macro_call

    # links and joints are counted as they are produced: a bomb stops at the joints limit
    produced = [0]
    max_elements = int(req["max_elements"])
    original_eval_all = xacro.eval_all

    def eval_all(node, macros, symbols):
        if getattr(node, "tagName", None) in ("link", "joint"):
            produced[0] += 1
            if produced[0] > max_elements:
                raise LimitHit(f"the expansion produces more than {max_elements} <link> and <joint> "
                               "elements (a macro that expands without end?); raise the limit with "
                               "--limit joints=N")
        return original_eval_all(node, macros, symbols)

    xacro.eval_all = eval_all
    for name in ("message", "warning", "error", "print_location"):
        setattr(xacro, name, _quiet)

    # the global symbols: only what is listed here exists
    py = {"len": _f_len, "str": _f_str, "float": _f_float, "int": _f_int, "bool": _f_bool,
          "list": _f_list, "tuple": _f_tuple, "min": _f_minmax(min), "max": _f_minmax(max),
          "round": _f_round, "abs": _f_abs, "sum": _f_sum, "sorted": _f_sorted, "range": _f_range,
          "any": _f_any, "all": _f_all, "map": _f_map}
    math_ns = {n: _math(n) for n in _MATH_FUNCTIONS if hasattr(math, n)}
    xacro_ns = {"load_yaml": load_yaml, "abs_filename": abs_filename, "dotify": dotify, "arg": arg,
                "message": _quiet, "warning": _quiet, "error": _quiet, "print_location": _quiet,
                "fatal": fatal, "tokenize": _tokenize}
    _ALLOWED_FUNCTIONS.update(py.values(), math_ns.values(), xacro_ns.values())
    g: dict = {}
    for k in ("list", "len", "str", "float", "int", "bool", "min", "max", "round", "sorted", "range",
              "map"):
        g[k] = py[k]
    g["True"], g["False"] = True, False
    g.update(math_ns)
    g.update(_MATH_CONSTANTS)
    g.update(load_yaml=load_yaml, abs_filename=abs_filename, dotify=dotify)
    g["python"] = Namespace("python", {**py, "True": True, "False": False})
    g["math"] = Namespace("math", {**math_ns, **_MATH_CONSTANTS})
    g["xacro"] = Namespace("xacro", xacro_ns)
    _GLOBALS.clear()
    _GLOBALS.update(g)
    xacro._global_symbols = _GLOBALS
    xacro.safe_eval = safe_eval
    return env_read


def _find_package(pkg: str, search_dirs, start: str):
    """As :func:`stiffopt.description.find_package`, but a folder found above the description
    (not in the given package folders) must be a ROS package (hold a ``package.xml``), so that
    ``$(find home)`` cannot open the user's home folder to includes."""
    from pathlib import Path

    if not pkg or "/" in pkg or pkg in (".", "..") or pkg.startswith("."):
        return None
    for d in map(Path, search_dirs):
        if d.name == pkg and d.is_dir():
            return str(d)
        if (d / pkg).is_dir():
            return str(d / pkg)
    for a in list(Path(start).resolve().parents)[:8]:
        for cand in (a, a / pkg):
            if cand.name == pkg and cand.is_dir() and (cand / "package.xml").is_file():
                return str(cand)
    return None


# ---------------------------------------------------------------------------------- main
def _limits(req: dict) -> None:
    try:
        import resource
    except ImportError:  # pragma: no cover - not POSIX: the caller's timeout still holds
        return
    mem = int(req["max_memory_bytes"])
    cpu = int(req["max_seconds"]) + 1
    for lim, val in ((getattr(resource, "RLIMIT_AS", None), mem), (resource.RLIMIT_CPU, cpu),
                     (getattr(resource, "RLIMIT_FSIZE", None), 0),
                     (getattr(resource, "RLIMIT_CORE", None), 0)):
        if lim is None:
            continue
        try:
            _, hard = resource.getrlimit(lim)
            hard_v = val if hard == resource.RLIM_INFINITY else min(val, hard)
            resource.setrlimit(lim, (hard_v, hard_v))
        except (ValueError, OSError):  # pragma: no cover - a platform that refuses the limit
            pass


def _answer(obj) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def main() -> int:
    req = json.loads(sys.stdin.readline())
    _limits(req)
    sys.setrecursionlimit(4000)
    global MAX_STR
    MAX_STR = int(req.get("max_str", MAX_STR))
    for d in req.get("sys_path") or ():  # after the standard library: never shadows it
        if d not in sys.path:
            sys.path.append(d)
    try:
        import xacro
    except ImportError:
        _answer({"ok": False, "kind": "missing", "message": "the 'xacro' package is not installed (pip install xacro)"})
        return 0
    try:
        env_read = _install(req)
        del xacro.all_includes[:]
        doc = xacro.process_file(req["path"], mappings={str(k): str(v) for k, v in req["args"].items()})
        text = doc.toxml()
        if len(text) > int(req["max_file_bytes"]):
            raise LimitHit(f"the expanded URDF is {len(text)} bytes, more than the limit of "
                           f"{int(req['max_file_bytes'])} bytes (raise it with --limit description_mib=N)")
        _answer({"ok": True, "xml": text, "includes": list(dict.fromkeys(xacro.all_includes)),
                 "env_read": env_read, "messages": MESSAGES[:20]})
    except BaseException as exc:  # noqa: BLE001 - every failure becomes the one-line answer
        inner = _innermost(exc)
        if isinstance(inner, MemoryError):
            _answer({"ok": False, "kind": "memory", "message": "memory"})
        elif isinstance(inner, RecursionError):
            _answer({"ok": False, "kind": "format", "message": "macros, blocks or properties nested "
                     "too deeply (a macro that calls itself?)"})
        else:
            msg = _message(exc, inner)
            if ENV_READ:  # the details may quote an environment value: name the kind of error only
                label = ("a size limit was reached" if isinstance(inner, LimitHit) else
                         "an expression or file that is not allowed" if isinstance(inner, Refused) else
                         type(inner).__name__)
                msg = (f"{label} ({_where(exc)}); details not shown because the file read the "
                       f"environment variable{'s' if len(ENV_READ) > 1 else ''} {', '.join(ENV_READ)}")
            _answer({"ok": False, "kind": "limit" if isinstance(inner, LimitHit) else "format",
                     "message": " ".join(msg.split())})
    return 0


def _innermost(exc: BaseException) -> BaseException:
    import xacro

    seen = 0
    while isinstance(exc, xacro.XacroException) and exc.exc is not None and seen < 50:
        exc, seen = exc.exc, seen + 1
    return exc


def _where(exc: BaseException) -> str:
    """``when evaluating expression '...'`` (the file's text, before substitutions), or ""."""
    import xacro

    where = ""
    e, seen = exc, 0
    while isinstance(e, xacro.XacroException) and seen < 50:
        if e.suffix and "expression" in str(e.suffix):
            where = str(e.suffix).strip()
        if e.exc is None:
            break
        e, seen = e.exc, seen + 1
    return where or "expression unknown"


def _message(exc: BaseException, inner: BaseException) -> str:
    """One line: the reason, and the expression it came from (the file's own text)."""
    import xacro

    where = _where(exc)
    where = "" if where == "expression unknown" else where
    if isinstance(inner, (Refused, LimitHit)):
        why = str(inner)
    elif isinstance(inner, SyntaxError):
        why = f"invalid expression syntax ({inner.msg})"
    elif isinstance(inner, xacro.XacroException):
        why = (super(xacro.XacroException, inner).__str__() or "xacro error")
    elif isinstance(inner, OSError):
        why = inner.strerror or type(inner).__name__
    else:
        text = str(inner)
        why = f"{type(inner).__name__}: {text}" if text else type(inner).__name__
    if exc is not inner and isinstance(exc, xacro.XacroException) and not isinstance(inner, (Refused, LimitHit)):
        top = super(xacro.XacroException, exc).__str__()
        if top and top != "None" and not top.startswith("<class"):
            why = f"{top} {why}"
    out = f"{why} ({where})" if where else why
    return " ".join(out.split())


if __name__ == "__main__":
    sys.exit(main())
