"""Python law source → C99, for the subset the laws and the fused kernel's rows are written in.

The exported controller is not a second copy of the laws: this module reads the source of the
functions the compiled kernels run (the :func:`adaptive_rb._jit.law` functions of
:mod:`adaptive_rb.terms` and the rows of :mod:`adaptive_rb.controllers._fused`) with :mod:`ast`
and writes the same arithmetic, operation for operation, as C. A law edited at its home is
picked up at the next export; a construct outside the subset is refused, naming the function,
the line and the construct, never approximated.

The subset (what numba's nopython mode compiles in these files):

- scalars are ``double`` (a comparison is 0.0/1.0 as in numpy), loop indices ``int``;
- ``+ - * / **``, unary ``-``, ``not``, ``and``/``or``, one comparison per test, ``x if c else y``;
- ``abs``, ``np.sqrt``, ``np.exp``, ``np.tanh``, ``np.sign``, ``np.minimum``, ``np.maximum``, ``np.inf``;
- ``for i in range(a[, b])`` and ``for j, x in ((0, ...), (1, ...))`` (unrolled), ``if``/``else``,
  tuple assignment from a function returning a tuple, augmented assignment;
- subscripts of the arrays the caller declares (``ArraySpec``), the parameter block ``P[i, col]``
  with a column that folds to a constant (it becomes a named field of the parameter struct), and
  a constant array (the term flags, folded: a branch on a flag is emitted only when taken);
- module globals that are numbers are folded (numba freezes them at compile time the same way).
"""
from __future__ import annotations

import ast
import inspect
import math
import textwrap
import types
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Untranslatable", "ArraySpec", "Translator", "C_HELPERS"]


class Untranslatable(NotImplementedError):
    """A construct outside the subset this translator writes as C (the message names where)."""


#: Helpers with numpy's semantics where C's differ (sign of 0 and NaN, NaN-propagating min/max).
C_HELPERS = """\
static inline double arb_sign(double x) { return x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : (x == 0.0 ? 0.0 : x)); }
static inline double arb_min(double a, double b) { return (a < b || a != a) ? a : b; }
static inline double arb_max(double a, double b) { return (a > b || a != a) ? a : b; }
"""

_MATH = {"sqrt": "sqrt", "exp": "exp", "tanh": "tanh", "sign": "arb_sign", "minimum": "arb_min",
         "maximum": "arb_max", "abs": "fabs", "absolute": "fabs"}
_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*"}
_CMPOPS = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
_C_KEYWORDS = {"auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else", "enum",
               "extern", "float", "for", "goto", "if", "inline", "int", "long", "register", "restrict", "return",
               "short", "signed", "sizeof", "static", "struct", "switch", "typedef", "union", "unsigned", "void",
               "volatile", "while"}


@dataclass(frozen=True)
class ArraySpec:
    """How an array parameter name is declared in C.

    Attributes
    ----------
    ctype : str
        Element type, ``"double"`` or ``"long long"``.
    row : str or None
        Width of the second axis (a C constant expression) for a 2-D array, None for 1-D.
    readonly : bool
        A 1-D array no translated function writes (declared ``const``; a write is refused).
    """

    ctype: str = "double"
    row: str | None = None
    readonly: bool = False


@dataclass
class _Fn:
    """A translated function: its C name, outputs, parameters kept in C, and its text."""

    cname: str
    n_out: int
    params: list[str]
    dropped: set[str]
    params_all: list[str] = field(default_factory=list)
    arrays: set = field(default_factory=set)
    text: str = ""


@dataclass
class _Scope:
    consts: list[dict] = field(default_factory=lambda: [{}])
    used: set = field(default_factory=set)
    ints: set = field(default_factory=set)

    def lookup(self, name):
        for d in reversed(self.consts):
            if name in d:
                return True, d[name]
        return False, None


class Translator:
    """Translate Python functions (and every function they call) into C99 ``static inline`` functions.

    Parameters
    ----------
    prefix : str
        C identifier prefix of every emitted function.
    n_macro : str
        The C macro holding the number of joints (``x.shape[0]`` of an input array folds to it).
    arrays : dict of str to ArraySpec
        Array parameters by name; any other subscripted parameter is a 1-D ``double`` array.
    params_name : str
        The parameter-block argument (``P``): ``P[i, col]`` becomes ``P->FIELD[i]`` (``[k]``).
    columns : dict of int to (str, int or None)
        Column of ``P`` → (field, index in the field's row, None for a width-1 field).
    constant_arrays : dict of str to sequence
        Arguments folded into the code (the term flags); dropped from the C signatures.
    """

    def __init__(self, prefix: str, n_macro: str, arrays: dict[str, ArraySpec], params_name: str,
                 params_type: str, columns: dict[int, tuple[str, int | None]],
                 constant_arrays: dict[str, tuple]):
        self.prefix, self.n_macro, self.arrays = prefix, n_macro, arrays
        self.params_name, self.params_type, self.columns = params_name, params_type, columns
        self.constant_arrays = constant_arrays
        self._done: dict[object, _Fn] = {}
        self._order: list[_Fn] = []
        self._names: set[str] = set()

    # ------------------------------------------------------------------ API
    def function(self, fn) -> _Fn:
        """Translate ``fn`` (a Python function or a numba dispatcher) and its callees; memoised."""
        py = getattr(fn, "py_func", fn)
        if py in self._done:
            return self._done[py]
        if not isinstance(py, types.FunctionType):
            raise Untranslatable(f"{py!r} is not a Python function")
        return _FunctionWriter(self, py).write()

    def source(self) -> str:
        """Every translated function, callees before callers."""
        return "\n".join(f.text for f in self._order)

    def _register(self, py, fn: _Fn) -> None:
        self._done[py] = fn

    def _unique(self, base: str) -> str:
        name = f"{self.prefix}_{base.lstrip('_')}"
        k = 2
        while name in self._names:
            name = f"{self.prefix}_{base.lstrip('_')}_{k}"
            k += 1
        self._names.add(name)
        return name


def _lit(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    x = float(value)
    if math.isnan(x):
        raise Untranslatable("a NaN constant")
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    text = repr(x)
    return text if x >= 0 else f"({text})"


class _FunctionWriter:
    def __init__(self, tr: Translator, py: types.FunctionType):
        self.tr, self.py = tr, py
        src = textwrap.dedent(inspect.getsource(py))
        tree = ast.parse(src)
        node = tree.body[0]
        if not isinstance(node, ast.FunctionDef):
            raise Untranslatable(f"{py.__qualname__}: not a plain function definition")
        self.node = node
        self.where = f"{py.__module__}.{py.__qualname__}"
        self.firstline = py.__code__.co_firstlineno
        self.globals = py.__globals__
        self.args = [a.arg for a in node.args.args]
        if node.args.vararg or node.args.kwarg or node.args.kwonlyargs or node.args.defaults:
            self._refuse(node, "only positional parameters without defaults")
        self.scope = _Scope()
        self.indexed, self.subscripted, self.written, self.passed_arrays = set(), {}, set(), set()
        self._scan()
        self.assign_count = self._count_assignments(node.body)

    # -------------------------------------------------------------- helpers
    def _refuse(self, node, what: str):
        line = self.firstline + getattr(node, "lineno", 1) - 1
        raise Untranslatable(f"{self.where} (line {line}): {what} is outside the C subset")

    def _scan(self) -> None:
        """Which parameters are arrays (and of what rank), which are used as indices, which are written."""
        for sub in ast.walk(self.node):
            if isinstance(sub, ast.Subscript) and isinstance(sub.value, ast.Name):
                rank = len(sub.slice.elts) if isinstance(sub.slice, ast.Tuple) else 1
                self.subscripted[sub.value.id] = rank
                for inner in ast.walk(sub.slice):
                    if isinstance(inner, ast.Name):
                        self.indexed.add(inner.id)
            if isinstance(sub, (ast.Assign, ast.AugAssign)):
                for t in (sub.targets if isinstance(sub, ast.Assign) else [sub.target]):
                    if isinstance(t, ast.Subscript) and isinstance(t.value, ast.Name):
                        self.written.add(t.value.id)

    @staticmethod
    def _count_assignments(body) -> dict[str, int]:
        counts: dict[str, int] = {}
        for stmt in body:
            for sub in ast.walk(stmt):
                targets = []
                if isinstance(sub, ast.Assign):
                    targets = sub.targets
                elif isinstance(sub, (ast.AugAssign, ast.For)):
                    targets = [sub.target]
                for t in targets:
                    for name in ast.walk(t):
                        if isinstance(name, ast.Name) and isinstance(name.ctx, ast.Store):
                            counts[name.id] = counts.get(name.id, 0) + 1
        return counts

    def _resolve(self, node):
        """The Python object a Name or dotted Attribute refers to in the function's module, or raise."""
        if isinstance(node, ast.Name):
            if node.id in self.globals:
                return self.globals[node.id]
            import builtins
            if hasattr(builtins, node.id):
                return getattr(builtins, node.id)
            self._refuse(node, f"the unknown name {node.id!r}")
        if isinstance(node, ast.Attribute):
            return getattr(self._resolve(node.value), node.attr)
        self._refuse(node, type(node).__name__)

    def _local(self, name: str) -> bool:
        return name in self.args or name in self.assign_count

    # -------------------------------------------------------------- constants
    def const(self, node):
        """The value of ``node`` if it folds to a number at translation time, else None."""
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, bool)):
            return node.value
        if isinstance(node, ast.Name):
            found, value = self.scope.lookup(node.id)
            if found:
                return value
            if self._local(node.id):
                return None
            obj = self.globals.get(node.id)
            if isinstance(obj, (int, float, np.integer, np.floating)) and not isinstance(obj, bool):
                return obj
            return None
        if isinstance(node, ast.Attribute):
            if isinstance(node.value, ast.Name) and not self._local(node.value.id):
                try:
                    obj = self._resolve(node)
                except (AttributeError, Untranslatable):
                    return None
                if isinstance(obj, (int, float, np.integer, np.floating)) and not isinstance(obj, bool):
                    return obj
            return None
        if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name):
            name = node.value.id
            if name in self.tr.constant_arrays and name in self.args:
                k = self.const(node.slice)
                if k is None:
                    self._refuse(node, f"a non-constant index into the constant array {name!r}")
                return self.tr.constant_arrays[name][int(k)]
            # x.shape[0]
        if (isinstance(node, ast.Subscript) and isinstance(node.value, ast.Attribute)
                and node.value.attr == "shape" and isinstance(node.value.value, ast.Name)
                and node.value.value.id in self.args and self.const(node.slice) == 0):
            return _Macro(self.tr.n_macro)
        if isinstance(node, ast.BinOp) and type(node.op) in (ast.Add, ast.Sub, ast.Mult):
            a, b = self.const(node.left), self.const(node.right)
            if a is None or b is None or isinstance(a, _Macro) or isinstance(b, _Macro):
                return None
            return {ast.Add: a + b, ast.Sub: a - b, ast.Mult: a * b}[type(node.op)]
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            a = self.const(node.operand)
            return None if a is None or isinstance(a, _Macro) else -a
        return None

    # -------------------------------------------------------------- expressions
    def expr(self, node) -> str:
        c = self.const(node)
        if c is not None:
            return c.text if isinstance(c, _Macro) else _lit(c)
        if isinstance(node, ast.Name):
            if not self._local(node.id):
                self._refuse(node, f"the global {node.id!r} (not a number)")
            self.scope.used.add(node.id)
            return self._cname(node.id)
        if isinstance(node, ast.BinOp):
            a, b = self.expr(node.left), self.expr(node.right)
            if type(node.op) in _BINOPS:
                return f"({a} {_BINOPS[type(node.op)]} {b})"
            if isinstance(node.op, ast.Div):
                return f"((double)({a}) / ({b}))"
            if isinstance(node.op, ast.Pow):
                return f"pow({a}, {b})"
            self._refuse(node, f"the operator {type(node.op).__name__}")
        if isinstance(node, ast.UnaryOp):
            a = self.expr(node.operand)
            if isinstance(node.op, ast.USub):
                return f"(-{a})"
            if isinstance(node.op, ast.UAdd):
                return a
            if isinstance(node.op, ast.Not):
                return f"(!{a})"
            self._refuse(node, f"the operator {type(node.op).__name__}")
        if isinstance(node, ast.BoolOp):
            op = " && " if isinstance(node.op, ast.And) else " || "
            return "(" + op.join(self.expr(v) for v in node.values) + ")"
        if isinstance(node, ast.Compare):
            if len(node.ops) != 1 or type(node.ops[0]) not in _CMPOPS:
                self._refuse(node, "a chained comparison or 'is'/'in'")
            return f"({self.expr(node.left)} {_CMPOPS[type(node.ops[0])]} {self.expr(node.comparators[0])})"
        if isinstance(node, ast.IfExp):
            return f"({self.expr(node.test)} ? {self.expr(node.body)} : {self.expr(node.orelse)})"
        if isinstance(node, ast.Call):
            text, n_out = self.call(node)
            if n_out != 1:
                self._refuse(node, "a call of a tuple-valued function inside an expression")
            return text
        if isinstance(node, ast.Subscript):
            return self.subscript(node)
        self._refuse(node, type(node).__name__)

    def call(self, node: ast.Call, outs: list[str] | None = None) -> tuple[str, int]:
        if node.keywords:
            self._refuse(node, "a keyword argument")
        obj = self._resolve(node.func)
        name = getattr(obj, "__name__", None)
        numpy_fn = isinstance(obj, np.ufunc) or (getattr(obj, "__module__", None) or "").startswith("numpy")
        if obj is abs or (numpy_fn and name in _MATH):
            args = ", ".join(self.expr(a) for a in node.args)
            return f"{_MATH['abs' if obj is abs else name]}({args})", 1
        if numpy_fn or getattr(obj, "__module__", None) == "builtins":
            self._refuse(node, f"the call of {name}")
        fn = self.tr.function(obj)
        if len(node.args) != len(fn.params_all):
            self._refuse(node, f"a call of {name} with {len(node.args)} arguments (it takes {len(fn.params_all)})")
        text = [self._argument(a, p in fn.arrays) for p, a in zip(fn.params_all, node.args) if p not in fn.dropped]
        if outs is not None:
            text += [f"&{o}" for o in outs]
        return f"{fn.cname}({', '.join(text)})", fn.n_out

    def _argument(self, node, array: bool) -> str:
        """An argument; a parameter passed on where the callee takes an array is an array here too."""
        if isinstance(node, ast.Name) and node.id in self.args and (array or node.id == self.tr.params_name):
            if node.id != self.tr.params_name:
                self.passed_arrays.add(node.id)
            self.scope.used.add(node.id)
            return self._cname(node.id)
        if array:
            self._refuse(node, "an array argument that is not an array parameter")
        return self.expr(node)

    def subscript(self, node: ast.Subscript) -> str:
        if not isinstance(node.value, ast.Name) or node.value.id not in self.args:
            self._refuse(node, "a subscript of anything but an array parameter")
        name = node.value.id
        self.scope.used.add(name)
        idx = node.slice.elts if isinstance(node.slice, ast.Tuple) else [node.slice]
        if any(isinstance(i, ast.Slice) for i in idx):
            self._refuse(node, "a slice outside a whole-row copy")
        if name == self.tr.params_name:
            if len(idx) != 2:
                self._refuse(node, f"{name}[...] with other than (joint, column)")
            col = self.const(idx[1])
            if col is None:
                self._refuse(node, f"a column of {name} that is not a constant")
            if int(col) not in self.tr.columns:
                self._refuse(node, f"column {int(col)} of {name} (a term that is off or unknown)")
            fld, k = self.tr.columns[int(col)]
            text = f"{self._cname(name)}->{fld}[{self._index(idx[0])}]"
            return text if k is None else f"{text}[{k}]"
        return self._cname(name) + "".join(f"[{self._index(i)}]" for i in idx)

    def _index(self, node) -> str:
        c = self.const(node)
        if c is not None:
            return c.text if isinstance(c, _Macro) else str(int(c))
        return self.expr(node)

    def _cname(self, name: str) -> str:
        return name + "_" if name in _C_KEYWORDS else name

    # -------------------------------------------------------------- statements
    def block(self, body, depth: int) -> list[str]:
        lines: list[str] = []
        for stmt in body:
            lines += self.stmt(stmt, depth)
        return lines

    def stmt(self, node, depth: int) -> list[str]:
        pad = "    " * depth
        if isinstance(node, ast.Expr):
            if isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
                return []
            if isinstance(node.value, ast.Call):
                text, _ = self.call(node.value)
                return [f"{pad}{text};"]
            self._refuse(node, "an expression statement")
        if isinstance(node, ast.Pass):
            return []
        if isinstance(node, ast.Assign):
            if len(node.targets) != 1:
                self._refuse(node, "a chained assignment")
            return self.assign(node.targets[0], node.value, node, pad, depth)
        if isinstance(node, ast.AugAssign):
            op = {ast.Add: "+=", ast.Sub: "-=", ast.Mult: "*="}.get(type(node.op))
            if op is None:
                self._refuse(node, f"the augmented operator {type(node.op).__name__}")
            return [f"{pad}{self.target(node.target)} {op} {self.expr(node.value)};"]
        if isinstance(node, ast.If):
            test = self.const(node.test)
            if test is not None:
                return self.block(node.body if test else node.orelse, depth)
            lines = [f"{pad}if ({self.expr(node.test)}) {{", *self.block(node.body, depth + 1)]
            if node.orelse:
                lines += [f"{pad}}} else {{", *self.block(node.orelse, depth + 1)]
            return lines + [f"{pad}}}"]
        if isinstance(node, ast.For):
            return self.loop(node, pad, depth)
        if isinstance(node, ast.Return):
            return self.ret(node, pad)
        self._refuse(node, type(node).__name__)

    def target(self, node) -> str:
        if isinstance(node, ast.Name):
            self.scope.used.add(node.id)
            return self._cname(node.id)
        if isinstance(node, ast.Subscript):
            return self.subscript(node)
        self._refuse(node, f"the assignment target {type(node).__name__}")

    def assign(self, target, value, node, pad, depth) -> list[str]:
        if isinstance(target, ast.Name):
            c = self.const(value)
            if c is not None and self.assign_count.get(target.id) == 1 and depth == 1 and not isinstance(c, _Macro):
                self.scope.consts[0][target.id] = c  # single top-level assignment of a constant: folded
                return []
            if isinstance(c, _Macro) and self.assign_count.get(target.id) == 1:
                self.scope.consts[0][target.id] = c
                return []
            return [f"{pad}{self.target(target)} = {self.expr(value)};"]
        if isinstance(target, ast.Tuple):
            names = target.elts
            if not all(isinstance(t, ast.Name) for t in names):
                self._refuse(node, "a tuple target that is not all names")
            if isinstance(value, ast.Call):
                outs = [self.target(t) for t in names]
                text, n_out = self.call(value, outs)
                if n_out != len(outs):
                    self._refuse(node, f"unpacking {n_out} values into {len(outs)} names")
                return [f"{pad}{text};"]
            if isinstance(value, ast.Tuple) and len(value.elts) == len(names):
                stored = {t.id for t in names}
                if any(isinstance(x, ast.Name) and x.id in stored for v in value.elts for x in ast.walk(v)):
                    self._refuse(node, "a tuple assignment that reads what it writes")
                lines = []
                for t, v in zip(names, value.elts):
                    lines += self.assign(t, v, node, pad, depth)
                return lines
            self._refuse(node, "this tuple assignment")
        if isinstance(target, ast.Subscript):
            idx = target.slice.elts if isinstance(target.slice, ast.Tuple) else [target.slice]
            if len(idx) == 2 and isinstance(idx[1], ast.Slice) and idx[1].lower is None and idx[1].upper is None:
                src = value
                if not (isinstance(src, ast.Subscript) and isinstance(src.slice, ast.Tuple)
                        and len(src.slice.elts) == 2 and isinstance(src.slice.elts[1], ast.Slice)):
                    self._refuse(node, "a row assignment from anything but a whole row")
                row = self.tr.arrays.get(target.value.id, ArraySpec()).row
                if row is None or self.tr.arrays.get(src.value.id, ArraySpec()).row != row:
                    self._refuse(node, "a row copy between arrays of unknown or different widths")
                dst_n, src_n = self._cname(target.value.id), self._cname(src.value.id)
                self.scope.used.update({target.value.id, src.value.id})
                i_dst, i_src = self._index(idx[0]), self._index(src.slice.elts[0])
                return [f"{pad}for (int k_ = 0; k_ < {row}; ++k_) {dst_n}[{i_dst}][k_] = {src_n}[{i_src}][k_];"]
            return [f"{pad}{self.subscript(target)} = {self.expr(value)};"]
        self._refuse(node, f"the assignment target {type(target).__name__}")

    def loop(self, node: ast.For, pad, depth) -> list[str]:
        if node.orelse:
            self._refuse(node, "for ... else")
        it = node.iter
        if (isinstance(it, ast.Call) and isinstance(it.func, ast.Name) and it.func.id == "range"
                and 1 <= len(it.args) <= 2 and isinstance(node.target, ast.Name)):
            lo, hi = ("0", self._index(it.args[0])) if len(it.args) == 1 else (self._index(it.args[0]),
                                                                                self._index(it.args[1]))
            var = self._cname(node.target.id)
            self.scope.ints.add(node.target.id)
            self.scope.used.add(node.target.id)
            return [f"{pad}for ({var} = {lo}; {var} < {hi}; ++{var}) {{", *self.block(node.body, depth + 1),
                    f"{pad}}}"]
        if isinstance(it, ast.Tuple) and all(isinstance(e, ast.Tuple) for e in it.elts):
            targets = node.target.elts if isinstance(node.target, ast.Tuple) else [node.target]
            lines = []
            for item in it.elts:  # unrolled: a constant element is folded, the others assigned
                if len(item.elts) != len(targets) or not all(isinstance(t, ast.Name) for t in targets):
                    self._refuse(node, "an unrolled loop whose items do not match its targets")
                self.scope.consts.append({})
                body = [f"{pad}{{"]
                for t, v in zip(targets, item.elts):
                    c = self.const(v)
                    if c is not None:
                        self.scope.consts[-1][t.id] = c
                    else:
                        body.append(f"{pad}    {self.target(t)} = {self.expr(v)};")
                body += self.block(node.body, depth + 1)
                self.scope.consts.pop()
                lines += body + [f"{pad}}}"]
            return lines
        self._refuse(node, "a loop other than range() or a literal tuple of tuples")

    def ret(self, node: ast.Return, pad) -> list[str]:
        if node.value is None:
            return [f"{pad}return;"] if self.fn.n_out == 0 else self._refuse(node, "a bare return")
        values = node.value.elts if isinstance(node.value, ast.Tuple) else [node.value]
        if len(values) != self.fn.n_out:
            self._refuse(node, f"returns of {len(values)} and {self.fn.n_out} values")
        if self.fn.n_out == 1:
            return [f"{pad}return {self.expr(values[0])};"]
        return [*(f"{pad}*r{k}_ = {self.expr(v)};" for k, v in enumerate(values)), f"{pad}return;"]

    # -------------------------------------------------------------- the function
    def _n_out(self) -> int:
        counts = set()
        for sub in ast.walk(self.node):
            if isinstance(sub, ast.Return):
                counts.add(0 if sub.value is None else len(sub.value.elts) if isinstance(sub.value, ast.Tuple) else 1)
        if len(counts) > 1:
            self._refuse(self.node, f"returns of different lengths {sorted(counts)}")
        return counts.pop() if counts else 0

    def _param_decl(self, name: str) -> str:
        c = self._cname(name)
        if name == self.tr.params_name:
            return f"const {self.tr.params_type} *{c}"
        if name in self.subscripted:
            spec = self.tr.arrays.get(name, ArraySpec())
            if self.subscripted[name] == 2 or spec.row is not None:
                if spec.row is None:
                    self._refuse(self.node, f"the 2-D array {name!r} without a declared row width")
                return f"{spec.ctype} {c}[][{spec.row}]"
            if spec.readonly and name in self.written:
                self._refuse(self.node, f"a write into the read-only array {name!r}")
            return f"{'const ' if spec.readonly else ''}{spec.ctype} *{c}"
        if name in self.tr.arrays and name not in self.scope.used:  # unused here: declared as the caller passes it
            spec = self.tr.arrays[name]
            return (f"{spec.ctype} {c}[][{spec.row}]" if spec.row
                    else f"{'const ' if spec.readonly else ''}{spec.ctype} *{c}")
        if name in self.passed_arrays:  # an array only passed on
            if name not in self.tr.arrays:
                self._refuse(self.node, f"the array {name!r} passed on without a declared type")
            spec = self.tr.arrays[name]
            if spec.row:
                return f"{spec.ctype} {c}[][{spec.row}]"
            return f"{'const ' if spec.readonly else ''}{spec.ctype} *{c}"
        return f"int {c}" if name in self.indexed else f"double {c}"

    def write(self) -> _Fn:
        tr = self.tr
        dropped = {a for a in self.args if a in tr.constant_arrays}
        fn = _Fn(tr._unique(self.py.__name__), self._n_out(), [a for a in self.args if a not in dropped], dropped)
        fn.params_all = self.args
        self.fn = fn
        tr._register(self.py, fn)
        body = self.block(self.node.body, 1)
        params = [self._param_decl(a) for a in fn.params]
        fn.arrays = {a for a in fn.params if a in self.subscripted or a in self.passed_arrays
                     or a == tr.params_name}
        if fn.n_out > 1:
            params += [f"double *r{k}_" for k in range(fn.n_out)]
        ret = "double" if fn.n_out == 1 else "void"
        locals_ = sorted(n for n in self.scope.used if n not in self.args)
        decls = [f"    int {self._cname(n)} = 0;" for n in locals_ if n in self.scope.ints]
        decls += [f"    double {self._cname(n)} = 0.0;" for n in locals_ if n not in self.scope.ints]
        if locals_:  # a local the folded flags leave unread is still a use for -Wall
            decls.append("    " + " ".join(f"(void){self._cname(n)};" for n in locals_))
        fn.text = (f"/* {self.where} (translated from its Python source) */\n"
                   f"static inline {ret} {fn.cname}({', '.join(params) or 'void'})\n{{\n"
                   + "\n".join(decls + body) + "\n}\n")
        tr._order.append(fn)
        return fn


class _Macro:
    """A C constant expression standing for a value known only to the C compiler (the joint count)."""

    def __init__(self, text: str):
        self.text = text
