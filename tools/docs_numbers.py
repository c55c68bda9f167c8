"""The figures the README and docs/ quote, rendered from the committed JSONs (docs/numbers.md).

    python tools/docs_numbers.py --check            # README.md and docs/**/*.md
    python tools/docs_numbers.py --write            # re-render every marked figure
    python tools/docs_numbers.py --check docs/performance.md
    python tools/docs_numbers.py --find benchmarks/results/sweep.json 1.43

A figure is marked inline; Markdown renders HTML comments as nothing, so the reader sees
only the number:

    <!-- num benchmarks/results/sweep.json cells[runtime=processes,workers=2].speedup .2f -->1.43<!-- /num -->

The opening comment holds the JSON file (from the project root), an expression and an
optional format. ``--check`` renders every marker and lists each whose text differs (file,
line, JSON and expression, what the JSON gives and what the text says), exit status 1;
``--write`` puts the rendered text in place. A marker that cannot be rendered (a missing
file, a path that does not resolve, a bad format) is an error naming its file and line
(exit status 2). Generated blocks (``<!-- NAME:begin -->`` ... ``<!-- NAME:end -->``, see
``BLOCKS``) are checked and written the same way, by their own renderer.

Expressions
    A path walks the JSON from its root: ``.key`` or ``["any key"]`` for a dict key,
    ``[3]`` or ``[-1]`` for a list index (on a dict, the key ``"3"``), ``[field=value]``
    (several: ``[a=1,b=x]``) for the one element of a list of dicts whose fields equal the
    values (a number compares as a number, ``"..."`` quotes a string), ``[?field=value]`` for
    all such elements, ``[?field]`` for the elements that have the field, ``[*]`` for every
    element and ``[a,b]`` for several keys (a list; what follows applies to each).
    ``{other/file.json}path`` reads another file. Paths, numbers, ``+ - * /``, parentheses
    and ``min max mean median sum len abs`` (of a list or of several arguments) combine,
    ``count(list,value)`` counts the elements equal to a value, ``list`` joins its arguments
    into one list, and an operation of a list and a number applies to each element; an
    expression has no spaces.

Formats
    A Python format spec (``,.0f``, ``.2f``, ``d``, ``.1%``), or a helper ``NAME:SPEC``:
    ``M`` millions (``1.41 M``), ``k`` thousands (``4.1 k``), ``x`` a ratio (``1.43x``),
    ``pct`` a percentage (``90 %``), ``range`` the least and largest of a list (``0.87-0.94``),
    ``ci`` an interval (``[745, 878]``: a two-element list, or a dict's ``lo`` and ``hi``),
    and for the statistics dicts ``{"mean", "sd", "lo", "hi", ...}`` of the reports ``pm``
    (``103.6 ± 9.9``) and ``mci`` (``47.7 [46.3, 49.0]``). Without a format an int or a
    string is written as it is; a float needs one.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import re
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_DOCS = ("README.md", "docs/**/*.md")

MARKER = re.compile(r"<!--\s*num\b(?P<spec>(?:(?!-->).)*)-->(?P<text>(?:(?!<!--).)*)"
                    r"<!--\s*/num\s*-->")
OPEN = re.compile(r"<!--\s*num\b")
CLOSE = re.compile(r"<!--\s*/num\s*-->")

# Generated blocks: name -> (renderer script, its function of the parsed JSON, the JSON).
BLOCKS = {
    "bench_env": ("benchmarks/readme_table.py", "markdown_table", "benchmarks/results/env.json"),
    "forecast_table": ("studies/forecast_robustness.py", "markdown_table",
                       "docs/forecast/robustness.json"),
}
BLOCK = re.compile(r"<!-- (?P<name>[\w-]+):begin -->\n(?P<body>.*?)\n?<!-- (?P=name):end -->",
                   re.S)


class NumbersError(ValueError):
    """A marker that cannot be rendered; the message names its file and line."""


class PathError(ValueError):
    """An expression that does not parse or does not resolve (without a location)."""


# ---------------------------------------------------------------- expressions

_TOKEN = re.compile(r"""\s*(?:
    (?P<num>\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)
  | (?P<file>\{[^}]*\})
  | (?P<name>[A-Za-z_]\w*)
  | (?P<str>"[^"]*"|'[^']*')
  | (?P<op>[-+*/()\[\].,=?])
)""", re.X)

FUNCS = {"min": min, "max": max, "sum": sum, "len": len, "abs": abs, "list": list,
         "mean": lambda xs: sum(xs) / len(xs), "median": statistics.median, "count": None}


def _tokens(expr: str) -> list[tuple[str, str]]:
    out, i = [], 0
    while i < len(expr):
        m = _TOKEN.match(expr, i)
        if not m or m.end() == i:
            raise PathError(f"cannot read {expr[i:]!r} in {expr!r}")
        kind = m.lastgroup
        out.append((kind, m.group(kind)))
        i = m.end()
    return out


class _Many(list):
    """The elements a ``[*]`` or ``[?...]`` selected: what follows applies to each."""


def _literal(kind: str, text: str):
    if kind == "str":
        return text[1:-1]
    if kind == "num":
        return float(text) if any(c in text for c in ".eE") else int(text)
    return {"true": True, "false": False, "null": None}.get(text, text)


def _equal(value, want) -> bool:
    if isinstance(want, (int, float)) and not isinstance(want, bool):
        return isinstance(value, (int, float)) and not isinstance(value, bool) and value == want
    return value == want


def _where(trail: str) -> str:
    return f" at {trail}" if trail else " at the root"


def _step(value, sel, trail: str):
    """One selector applied to one JSON value."""
    kind, arg = sel
    if kind == "key":
        if not isinstance(value, dict):
            raise PathError(f"{trail or 'the root'} is a {type(value).__name__}, not a dict "
                            f"(key {arg!r})")
        if arg not in value:
            keys = ", ".join(map(repr, list(value)[:12]))
            raise PathError(f"no key {arg!r}{_where(trail)} (keys: {keys})")
        return value[arg]
    if kind == "index":
        if isinstance(value, dict):
            return _step(value, ("key", str(arg)), trail)
        if not isinstance(value, list):
            raise PathError(f"{trail or 'the root'} is a {type(value).__name__}, not a list")
        if not -len(value) <= arg < len(value):
            raise PathError(f"index {arg} out of range{_where(trail)} ({len(value)} elements)")
        return value[arg]
    if kind == "keys":
        return _Many(_step(value, ("key", k), trail) for k in arg)
    if kind == "all":
        if isinstance(value, dict):
            return _Many(value.values())
        if not isinstance(value, list):
            raise PathError(f"{trail or 'the root'} is a {type(value).__name__}, not a list")
        return _Many(value)
    # a filter: ("one" | "some", [(field, want), ...]) or ("has", field)
    if not isinstance(value, list):
        raise PathError(f"{trail or 'the root'} is a {type(value).__name__}, not a list")
    if kind == "has":
        return _Many(v for v in value if isinstance(v, dict) and arg in v)
    hits = [v for v in value if isinstance(v, dict)
            and all(f in v and _equal(v[f], w) for f, w in arg)]
    if kind == "some":
        return _Many(hits)
    cond = ",".join(f"{f}={_value_text(w)}" for f, w in arg)
    if len(hits) != 1:
        raise PathError(f"[{cond}] matches {len(hits)} elements{_where(trail)}, not one")
    return hits[0]


def _apply(value, sel, trail):
    if isinstance(value, _Many):
        out = _Many()
        for v in value:
            r = _step(v, sel, trail)
            out.extend(r) if isinstance(r, _Many) else out.append(r)
        return out
    return _step(value, sel, trail)


class _Parser:
    def __init__(self, expr: str, load, default_file: str):
        self.expr, self.toks, self.i = expr, _tokens(expr), 0
        self.load, self.default_file = load, default_file

    def peek(self, value=None):
        if self.i >= len(self.toks):
            return None
        tok = self.toks[self.i]
        return tok if value is None or tok[1] == value else None

    def take(self, value=None):
        tok = self.peek()
        if tok is None or (value is not None and tok[1] != value):
            found = "the end" if tok is None else repr(tok[1])
            raise PathError(f"expected {value or 'more'} but found {found} in {self.expr!r}")
        self.i += 1
        return tok

    def parse(self):
        v = self.sum()
        if self.peek() is not None:
            raise PathError(f"unexpected {self.peek()[1]!r} in {self.expr!r}")
        return v

    def _left_assoc(self, operand, ops: str):
        """``operand (op operand)*`` for the operators in ``ops``, left to right."""
        v = operand()
        while any(self.peek(op) for op in ops):
            op = self.take()[1]
            v = _arith(v, operand(), op, self.expr)
        return v

    def sum(self):
        return self._left_assoc(self.product, "+-")

    def product(self):
        return self._left_assoc(self.unary, "*/")

    def unary(self):
        if self.peek("-"):
            self.take()
            return _arith(0, self.unary(), "-", self.expr)
        return self.atom()

    def atom(self):
        tok = self.peek()
        if tok is None:
            raise PathError(f"{self.expr!r} ends too early")
        kind, text = tok
        if kind == "num":
            self.take()
            return _literal(kind, text)
        if text == "(":
            self.take()
            v = self.sum()
            self.take(")")
            return v
        if kind == "name" and text in FUNCS and self.toks[self.i + 1:self.i + 2] == [("op", "(")]:
            self.i += 2
            args = [self.sum()]
            while self.peek(","):
                self.take()
                args.append(self.sum())
            self.take(")")
            if text == "count":
                if len(args) != 2 or not isinstance(args[0], list):
                    raise PathError(f"count takes a list and a value in {self.expr!r}")
                return sum(_equal(x, args[1]) for x in args[0])
            if text == "list":
                return [x for a in args for x in (a if isinstance(a, list) else [a])]
            seq = list(args[0]) if len(args) == 1 and isinstance(args[0], list) else args
            if text == "abs":
                if len(seq) != 1:
                    raise PathError(f"abs takes one number in {self.expr!r}")
                return abs(_number(seq[0], self.expr))
            if not seq:
                raise PathError(f"{text}() of an empty list in {self.expr!r}")
            if text == "len":
                return len(seq)
            return FUNCS[text]([_number(x, self.expr) for x in seq])
        return self.path()

    def path(self):
        kind, text = self.peek()
        file = self.default_file
        if kind == "file":
            self.take()
            file = text[1:-1].strip()
        value, trail, first = self.load(file), "", True
        while True:
            tok = self.peek()
            if tok is None:
                break
            if tok[0] == "name" and first:
                self.take()
                sel, label = ("key", tok[1]), tok[1]
            elif tok[1] == "." and not first:
                self.take()
                name = self.take()
                if name[0] not in ("name", "num"):
                    raise PathError(f"expected a key after '.' in {self.expr!r}")
                sel, label = ("key", name[1]), "." + name[1]
            elif tok[1] == "[":
                sel, label = self.selector()
            else:
                break
            value = _apply(value, sel, trail)
            trail += label
            first = False
        if first:
            raise PathError(f"expected a path in {self.expr!r}")
        return list(value) if isinstance(value, _Many) else value

    def selector(self):
        self.take("[")
        tok = self.take()
        if tok[1] == "*":
            self.take("]")
            return ("all", None), "[*]"
        if tok[1] == "-" and self.peek() and self.peek()[0] == "num":
            n = self.take()
            self.take("]")
            return ("index", -int(n[1])), f"[-{n[1]}]"
        if tok[0] == "num" and self.peek("]"):
            self.take("]")
            return ("index", int(tok[1])), f"[{tok[1]}]"
        if tok[0] in ("str", "name") and (self.peek("]") or self.peek(",")):
            keys = [tok]
            while self.take()[1] == ",":
                keys.append(self.take())
                if keys[-1][0] not in ("str", "name"):
                    raise PathError(f"expected a key, found {keys[-1][1]!r} in {self.expr!r}")
            names = [k[1][1:-1] if k[0] == "str" else k[1] for k in keys]
            label = "[" + ",".join(k[1] for k in keys) + "]"
            return (("key", names[0]) if len(keys) == 1 else ("keys", names)), label
        some = tok[1] == "?"
        if some:
            tok = self.take()
            if tok[0] in ("name", "str") and self.peek("]"):        # [?field]: has the field
                self.take("]")
                field = tok[1] if tok[0] == "name" else tok[1][1:-1]
                return ("has", field), f"[?{tok[1]}]"
        conds = []
        while True:
            if tok[0] not in ("name", "str"):
                raise PathError(f"expected a field name, found {tok[1]!r} in {self.expr!r}")
            field = tok[1] if tok[0] == "name" else tok[1][1:-1]
            self.take("=")
            neg = bool(self.peek("-")) and bool(self.take())
            val = self.take()
            if val[0] not in ("name", "num", "str"):
                raise PathError(f"expected a value for {field}, found {val[1]!r} "
                                f"in {self.expr!r}")
            want = _literal(*val)
            if neg:
                want = -_number(want, self.expr)
            conds.append((field, want))
            end = self.take()
            if end[1] == "]":
                break
            if end[1] != ",":
                raise PathError(f"expected ',' or ']', found {end[1]!r} in {self.expr!r}")
            tok = self.take()
        label = "[" + ("?" if some else "") + ",".join(f"{f}={_value_text(w)}" for f, w in conds) + "]"
        return ("some" if some else "one", conds), label


def _number(v, expr):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise PathError(f"{v!r} is not a number in {expr!r}")
    return v


def _arith(a, b, op, expr):
    if isinstance(a, list) or isinstance(b, list):     # a list and a number: each element
        if isinstance(a, list) and isinstance(b, list):
            raise PathError(f"two lists in one operation in {expr!r}")
        return ([_arith(x, b, op, expr) for x in a] if isinstance(a, list)
                else [_arith(a, x, op, expr) for x in b])
    a, b = _number(a, expr), _number(b, expr)
    if op == "+":
        return a + b
    if op == "-":
        return a - b
    if op == "*":
        return a * b
    if b == 0:
        raise PathError(f"division by zero in {expr!r}")
    return a / b


def evaluate(expr: str, load, default_file: str = ""):
    """The value of ``expr``; ``load(file)`` gives a parsed JSON."""
    return _Parser(expr, load, default_file).parse()


# ---------------------------------------------------------------- formats

def _spec(value, spec: str) -> str:
    if isinstance(value, list):
        raise PathError(f"a list ({len(value)} elements) needs the range or ci format")
    if isinstance(value, float) and spec.endswith("d"):
        if not value.is_integer():
            raise PathError(f"{value!r} is not a whole number (format {spec!r})")
        value = int(value)
    if isinstance(value, float) and not spec:
        raise PathError(f"the float {value!r} needs a format")
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    try:
        return format(value, spec)
    except (ValueError, TypeError) as e:
        raise PathError(f"format {spec!r} of {value!r}: {e}") from None


def _stat(value, *keys):
    if not isinstance(value, dict) or any(k not in value for k in keys):
        raise PathError(f"{str(value)[:60]} is not a dict with {', '.join(keys)}")
    return [value[k] for k in keys]


def _interval(value, s):
    lo, hi = _stat(value, "lo", "hi") if isinstance(value, dict) else _pair(value, 2)
    return f"[{_spec(lo, s)}, {_spec(hi, s)}]"


def _pair(value, n=None):
    if not isinstance(value, list) or not value or (n and len(value) != n):
        want = f"a list of {n}" if n else "a non-empty list"
        raise PathError(f"{value!r} is not {want}")
    return value


HELPERS = {
    "M": lambda v, s: _spec(_number(v, "") / 1e6, s) + " M",
    "k": lambda v, s: _spec(_number(v, "") / 1e3, s) + " k",
    "x": lambda v, s: _spec(v, s) + "x",
    "pct": lambda v, s: _spec(_number(v, "") * 100, s) + " %",
    "range": lambda v, s: f"{_spec(min(_pair(v)), s)}-{_spec(max(_pair(v)), s)}",
    "ci": _interval,
    "pm": lambda v, s: " ± ".join(_spec(x, s) for x in _stat(v, "mean", "sd")),
    "mci": lambda v, s: f"{_spec(_stat(v, 'mean')[0], s)} {_interval(v, s)}",
}


def render(value, fmt: str = "") -> str:
    """``value`` written with ``fmt`` (a format spec or ``HELPER:SPEC``)."""
    name, _, spec = fmt.partition(":")
    if name in HELPERS:
        return HELPERS[name](value, spec)
    if isinstance(value, list):
        raise PathError(f"a list ({len(value)} elements) needs the range or ci format")
    if isinstance(value, (dict,)):
        raise PathError("the path ends at a dict, not a number")
    return _spec(value, fmt)


# ---------------------------------------------------------------- documents

@dataclass
class Marker:
    doc: str        # the document, as given (relative to the root when it is under it)
    line: int
    file: str       # the JSON, from the root
    expr: str
    fmt: str
    text: str       # what the document says
    want: str | None = None    # what the JSON gives (None: error)
    error: str | None = None
    span: tuple[int, int] = (0, 0)    # the text's columns in its line

    @property
    def where(self) -> str:
        return f"{self.doc}:{self.line}"

    @property
    def source(self) -> str:
        return f"{self.file} {self.expr}" + (f" {self.fmt}" if self.fmt else "")


def _split_spec(spec: str) -> list[str]:
    """Whitespace-separated words, keeping brackets, braces and quotes whole."""
    words, cur, depth, quote = [], "", 0, ""
    for c in spec.strip():
        if quote:
            cur += c
            quote = "" if c == quote else quote
        elif c in "\"'":
            cur, quote = cur + c, c
        elif c in "[{(":
            cur, depth = cur + c, depth + 1
        elif c in "]})":
            cur, depth = cur + c, depth - 1
        elif c.isspace() and depth == 0:
            if cur:
                words.append(cur)
            cur = ""
        else:
            cur += c
    if cur:
        words.append(cur)
    return words


class Loader:
    """Parsed JSONs by their path from the root, each read once."""

    def __init__(self, root: Path):
        self.root, self.cache = Path(root), {}

    def __call__(self, file: str):
        if not file:
            raise PathError("no JSON file named")
        if file not in self.cache:
            path = self.root / file
            if not path.is_file():
                raise PathError(f"{file}: no such file")
            try:
                self.cache[file] = json.loads(path.read_text())
            except json.JSONDecodeError as e:
                raise PathError(f"{file}: not JSON ({e})") from None
        return self.cache[file]


FENCE = re.compile(r"^\s*(```|~~~)")
CODE_SPAN = re.compile(r"(`+)(?:(?!\1).)+?\1")


def _prose_lines(text: str):
    """(number, line) outside fenced code, inline code spans blanked out (same length):
    a marker in code shows as written, so it is an example, not a figure."""
    fence = ""
    for n, line in enumerate(text.split("\n"), 1):
        m = FENCE.match(line)
        if m:
            fence = "" if fence and m.group(1) == fence else (fence or m.group(1))
            continue
        if not fence:
            yield n, CODE_SPAN.sub(lambda c: " " * len(c.group(0)), line)


def markers(text: str, doc: str, load) -> list[Marker]:
    """Every marker of a document, rendered; raises ``NumbersError`` on a malformed one."""
    out = []
    for n, line in _prose_lines(text):
        spans = list(MARKER.finditer(line))
        if len(OPEN.findall(line)) != len(spans) or len(CLOSE.findall(line)) != len(spans):
            raise NumbersError(f"{doc}:{n}: a '<!-- num ... -->' without its '<!-- /num -->' "
                               "on the same line (or the other way round)")
        for m in spans:
            words = _split_spec(m.group("spec"))
            if len(words) not in (2, 3):
                raise NumbersError(f"{doc}:{n}: a marker needs 'FILE.json EXPRESSION [FORMAT]', "
                                   f"found {m.group('spec').strip()!r}")
            file, expr, fmt = words[0], words[1], words[2] if len(words) == 3 else ""
            mk = Marker(doc, n, file, expr, fmt, m.group("text"), span=m.span("text"))
            try:
                mk.want = render(evaluate(expr, load, file), fmt)
            except PathError as e:
                mk.error = str(e)
            out.append(mk)
    return out


def _run_renderer(root: Path, name: str, load) -> str:
    script, func, file = BLOCKS[name]
    spec = importlib.util.spec_from_file_location(f"_block_{name}", root / script)
    if spec is None or not (root / script).is_file():
        raise PathError(f"{script}: no such renderer")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return getattr(mod, func)(load(file))


def rewrite(text: str, doc: str, load, root: Path = ROOT) -> tuple[str, list[Marker]]:
    """The document with every marker and block re-rendered, and the markers found."""
    found = markers(text, doc, load)
    errors = [m for m in found if m.error]
    if errors:
        raise NumbersError("\n".join(f"{m.where}: {m.source}: {m.error}" for m in errors))
    lines = text.split("\n")
    for m in sorted(found, key=lambda m: (m.line, -m.span[0])):
        a, b = m.span
        lines[m.line - 1] = lines[m.line - 1][:a] + m.want + lines[m.line - 1][b:]
    text = "\n".join(lines)

    def block(m):
        name = m.group("name")
        if name not in BLOCKS:
            return m.group(0)
        try:
            body = _run_renderer(root, name, load)
        except PathError as e:
            raise NumbersError(f"{doc}:{_line(text, m.start())}: block {name}: {e}") from None
        return f"<!-- {name}:begin -->\n{body}\n<!-- {name}:end -->"

    return BLOCK.sub(block, text), found


def _line(text: str, pos: int) -> int:
    return text.count("\n", 0, pos) + 1


def blocks_differ(text: str, doc: str, load, root: Path = ROOT) -> list[str]:
    """One line per generated block whose text is not its renderer's."""
    out = []
    for m in BLOCK.finditer(text):
        name = m.group("name")
        if name not in BLOCKS:
            continue
        try:
            body = _run_renderer(root, name, load)
        except PathError as e:
            raise NumbersError(f"{doc}:{_line(text, m.start())}: block {name}: {e}") from None
        if m.group("body") != body:
            old, new = m.group("body").split("\n"), body.split("\n")
            k = next((i for i, (a, b) in enumerate(zip(old, new)) if a != b), min(len(old),
                                                                                  len(new)))
            line = _line(text, m.start("body")) + k
            out.append(f"{doc}:{line}: block {name} ({BLOCKS[name][2]} through "
                       f"{BLOCKS[name][0]}): the JSON gives {new[k] if k < len(new) else ''!r}, "
                       f"the text says {old[k] if k < len(old) else ''!r}")
    return out


def documents(root: Path, names) -> list[Path]:
    paths = []
    for name in names:
        hits = sorted(root.glob(name)) if any(c in name for c in "*?[") else [root / name]
        for p in hits:
            if p not in paths:
                paths.append(p)
    return paths


def _label(root: Path, path: Path) -> str:
    try:
        return str(path.resolve().relative_to(root.resolve()))
    except ValueError:
        return str(path)


def check(root: Path = ROOT, names=DEFAULT_DOCS) -> tuple[list[str], list[str], int]:
    """(disagreements, errors, markers checked) over the documents."""
    load, bad, errors, count = Loader(root), [], [], 0
    for path in documents(root, names):
        doc = _label(root, path)
        if not path.is_file():
            errors.append(f"{doc}: no such document")
            continue
        text = path.read_text()
        try:
            found = markers(text, doc, load)
            bad.extend(blocks_differ(text, doc, load, root))
        except NumbersError as e:
            errors.append(str(e))
            continue
        count += len(found)
        for m in found:
            if m.error:
                errors.append(f"{m.where}: {m.source}: {m.error}")
            elif m.want != m.text:
                bad.append(f"{m.where}: {m.source}: the JSON gives {m.want!r}, "
                           f"the text says {m.text!r}")
    return bad, errors, count


def write(root: Path = ROOT, names=DEFAULT_DOCS) -> tuple[list[str], list[str]]:
    """Re-render every document in place: (documents changed, errors)."""
    load, changed, errors = Loader(root), [], []
    for path in documents(root, names):
        doc = _label(root, path)
        if not path.is_file():
            errors.append(f"{doc}: no such document")
            continue
        text = path.read_text()
        try:
            new, _ = rewrite(text, doc, load, root)
        except NumbersError as e:
            errors.append(str(e))
            continue
        if new != text:
            path.write_text(new)
            changed.append(doc)
    return changed, errors


# ---------------------------------------------------------------- finding a path

def _selector(items: list, i: int) -> str:
    """``[field=value]`` naming element ``i`` of a list of dicts by a unique scalar field,
    else ``[i]``."""
    row = items[i]
    if isinstance(row, dict) and all(isinstance(r, dict) for r in items):
        fields = [k for k, v in row.items() if isinstance(v, (str, int)) and not
                  isinstance(v, bool) and re.fullmatch(r"[A-Za-z_]\w*", k)]
        for n in (1, 2, 3):
            for combo in _combos(fields, n):
                key = [row[f] for f in combo]
                if sum([r.get(f) for f in combo] == key for r in items) == 1:
                    return "[" + ",".join(f"{f}={_value_text(row[f])}" for f in combo) + "]"
    return f"[{i}]"


def _combos(xs, n):
    if n == 0:
        yield ()
        return
    for i, x in enumerate(xs):
        for rest in _combos(xs[i + 1:], n - 1):
            yield (x, *rest)


def _value_text(v) -> str:
    if isinstance(v, str) and not re.fullmatch(r"[A-Za-z_][\w-]*", v or "-"):
        return json.dumps(v)
    return str(v)


def leaves(value, trail=""):
    """(path, number) for every number in a JSON value, lists of dicts named by a field."""
    if isinstance(value, dict):
        for k, v in value.items():
            step = f".{k}" if re.fullmatch(r"[A-Za-z_]\w*", k) else f"[{json.dumps(k)}]"
            if not trail and step.startswith("."):
                step = step[1:]
            yield from leaves(v, trail + step)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from leaves(v, trail + _selector(value, i))
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        yield trail, value


def find(value, text: str) -> list[tuple[str, str]]:
    """(path, format) of every number of ``value`` that renders as ``text``: the number
    of decimals of ``text``, plain, thousands-separated, millions, percent."""
    target = text.strip()
    decimals = len(target.split(".")[1].rstrip(" %Mkx")) if "." in target else 0
    fmts = [f".{decimals}f", f",.{decimals}f", f"M:.{decimals}f", f"pct:.{decimals}f",
            f"k:.{decimals}f", f"x:.{decimals}f"]
    out = []
    for path, v in leaves(value):
        for fmt in fmts:
            if render(v, fmt) == target:
                out.append((path, fmt))
                break
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--check", action="store_true", help="list the figures that differ")
    mode.add_argument("--write", action="store_true", help="re-render the marked figures")
    mode.add_argument("--find", nargs=2, metavar=("JSON", "TEXT"),
                      help="the paths of JSON whose number renders as TEXT")
    ap.add_argument("docs", nargs="*", help=f"documents (default: {' '.join(DEFAULT_DOCS)})")
    ap.add_argument("--root", type=Path, default=ROOT, help="project root (default: this one)")
    args = ap.parse_args(argv)
    names = args.docs or DEFAULT_DOCS
    if args.find:
        try:
            value = Loader(args.root)(args.find[0])
        except PathError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        hits = find(value, args.find[1])
        for path, fmt in hits:
            print(f"<!-- num {args.find[0]} {path} {fmt} -->{args.find[1]}<!-- /num -->")
        return 0 if hits else 1
    if args.write:
        changed, errors = write(args.root, names)
        for doc in changed:
            print(f"rewrote {doc}")
        for e in errors:
            print(f"error: {e}", file=sys.stderr)
        return 2 if errors else 0
    bad, errors, count = check(args.root, names)
    for line in bad:
        print(line)
    for e in errors:
        print(f"error: {e}", file=sys.stderr)
    print(f"{count} marked figures, {len(bad)} differ from their JSON, {len(errors)} errors",
          file=sys.stderr)
    return 2 if errors else (1 if bad else 0)


if __name__ == "__main__":
    sys.exit(main())
