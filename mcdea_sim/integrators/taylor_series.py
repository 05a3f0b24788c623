"""Taylor coefficients of the model's right-hand side, generated from its source.

(One module of about 600 lines: the reader of the source, the table of
operations and the code of order 0 share one numbering of the program's
values; they are one translation.)

The model's right-hand side (``Model.source``) is straight-line code of
elementary operations written by the effects. :func:`program` reads it
(its ``rhs`` function, with the compiled helpers it calls inlined from their
own Python source) into a :class:`Program`: the code that computes every
value at the point (order 0, :func:`order0_source`, compiled by numba) and
the series operations of the orders above (``taylor_ir`` writes them out as
LLVM IR). This is automatic differentiation in Taylor mode: every
intermediate value of the right-hand side becomes a truncated power series
in the time offset ``tau``, computed order by order with the recurrences of Moore's
"Methods and applications of interval analysis" (1979), chapter 3 (as in
Jorba and Zou, "A software package for the numerical integration of ODEs
by means of high-order Taylor methods", Exp. Math. 14, 2005, and heyoka):

=============  ==========================================================
``c = a * b``  ``c_k = sum_j a_j b_(k-j)``
``c = a / b``  ``c_k = (a_k - sum_(j>=1) b_j c_(k-j)) / b_0``
``c = a ** e`` ``c_k = sum_(j<k) (e (k - j) - j) a_(k-j) c_j / (k a_0)``
``sqrt``       ``c_k = (a_k - sum_(0<j<k) c_j c_(k-j)) / (2 c_0)``
``exp``        ``c_k = sum_(j>=1) j a_j c_(k-j) / k``
``log``        ``c_k = (a_k - sum_(0<j<k) j c_j a_(k-j) / k) / a_0``
``sin, cos``   ``s_k = sum j a_j c_(k-j) / k``, ``c_k = -sum j a_j s_(k-j) / k``
=============  ==========================================================

Values that depend only on parameters stay numbers; only those that depend
on the state or on time are series. Guards (``if ...: return CODE``) are
evaluated on the values at the point itself (order 0), as the right-hand
side evaluates them. The drive signals are series of time with closed forms
(:func:`signal_series`); piecewise signals have breaks the step must not
cross (:func:`signal_next_break`).

What is not smooth cannot be a Taylor series: a branch on the state that
chooses a value (a clamp, ``min``, ``max``, ``abs``) or a compiled helper
with a branch is refused with :class:`TaylorUnsupported`, naming the line.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import math
import textwrap

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from ..params import ConfigError
from ..signals import (
    CHIRP,
    CONSTANT,
    COSINE,
    PIECEWISE,
    RAMP,
    STEP,
    TWO_PI,
    U_KIND,
    U_PARAMS,
    U_SIDE,
    WAVEFORM,
    _other_signal_value,
    chirp_phase,
    waveform_phase,
    waveform_value,
    waveform_weight,
)


class TaylorUnsupported(ConfigError):
    """The right-hand side has something that is not a smooth function."""


@intrinsic
def fma(typingctx, a, b, c):
    """``a * b + c`` rounded once (LLVM's ``llvm.fma``: one instruction on
    CPUs with FMA; the same result on every lane of a vector)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        double = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [double],
                                              ir.FunctionType(double, [double] * 3))
        return builder.call(fn, args)
    return sig, codegen


# ---- the drive signals as series of time -------------------------------------------
#: 1 / k (a multiplication where the recurrences divide by the order)
RECIPROCALS = np.array([0.0] + [1.0 / k for k in range(1, 65)])


@njit(cache=True, error_model="numpy")
def _cos_of_quadratic(theta0: float, theta1: float, theta2: float, amp: float, T, row: int,
                      order: int) -> None:
    """``T[row, 1:order+1]`` = the coefficients of ``amp cos(theta0 + theta1 tau
    + theta2 tau^2)`` (order 0 is the caller's): the sine and cosine series of
    the phase, of which only the last two orders are needed at each step."""
    s_2, c_2 = 0.0, 0.0                 # orders k - 2 and k - 1
    s_1, c_1 = math.sin(theta0), math.cos(theta0)
    for k in range(1, order + 1):
        acc_s = theta1 * c_1
        acc_c = -theta1 * s_1
        if k >= 2:
            acc_s += 2.0 * theta2 * c_2
            acc_c -= 2.0 * theta2 * s_2
        s_k = acc_s * RECIPROCALS[k]
        c_k = acc_c * RECIPROCALS[k]
        T[row, k] = amp * c_k
        s_2, c_2, s_1, c_1 = s_1, c_1, s_k, c_k


@njit(cache=True, error_model="numpy")
def signal_series(t: float, u, side: int, T, row: int, order: int) -> None:
    """Taylor coefficients (orders 0..order) in ``tau`` of the command of
    ``side`` at ``t + tau`` into ``T[row]`` (valid up to the next break,
    :func:`signal_next_break`); order 0 is exactly ``signal_value(t, u, side)``."""
    base = side * U_SIDE
    kind = u[base + U_KIND]
    p = base + U_PARAMS
    for k in range(order + 1):
        T[row, k] = 0.0
    if kind == CONSTANT:
        T[row, 0] = u[p]
    elif kind == COSINE:
        w = TWO_PI * u[p + 2]
        theta = w * t + u[p + 3]
        ac = u[p + 1]
        cs = math.cos(theta)
        sn = math.sin(theta)
        T[row, 0] = u[p] + ac * cs
        # d^k/dt^k cos(theta) = w^k cos(theta + k pi / 2)
        f = ac
        for k in range(1, order + 1, 4):
            f = f * w * RECIPROCALS[k]
            T[row, k] = -f * sn
            if k + 1 <= order:
                f = f * w * RECIPROCALS[k + 1]
                T[row, k + 1] = -f * cs
            if k + 2 <= order:
                f = f * w * RECIPROCALS[k + 2]
                T[row, k + 2] = f * sn
            if k + 3 <= order:
                f = f * w * RECIPROCALS[k + 3]
                T[row, k + 3] = f * cs
    elif kind == CHIRP:
        T[row, 0] = _other_signal_value(t, u, side)
        f0 = u[p + 2]
        f1 = u[p + 3]
        duration = u[p + 5]
        tau = t - u[p + 4]
        theta0 = chirp_phase(tau, f0, f1, duration) + u[p + 6]
        if tau < 0.0:
            theta1, theta2 = TWO_PI * f0, 0.0
        elif tau < duration:
            rate = (f1 - f0) / duration
            theta1, theta2 = TWO_PI * (f0 + rate * tau), math.pi * rate
        else:
            theta1, theta2 = TWO_PI * f1, 0.0
        _cos_of_quadratic(theta0, theta1, theta2, u[p + 1], T, row, order)
    elif kind == WAVEFORM:
        _waveform_series(t, u, p, T, row, order)
    elif kind == STEP:
        T[row, 0] = _other_signal_value(t, u, side)
    elif kind == RAMP:
        T[row, 0] = _other_signal_value(t, u, side)
        if u[p + 2] <= t < u[p + 3] and order >= 1:
            T[row, 1] = (u[p + 1] - u[p]) / (u[p + 3] - u[p + 2])
    elif kind == PIECEWISE:
        T[row, 0] = _other_signal_value(t, u, side)
        n = int(u[p])
        times = int(u[p + 2])
        values = times + n
        if u[p + 1] != 0.0 and order >= 1 and u[times] <= t < u[times + n - 1]:
            lo = 0
            hi = n - 1
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if u[times + mid] <= t:
                    lo = mid
                else:
                    hi = mid
            T[row, 1] = ((u[values + hi] - u[values + lo])
                         / (u[times + hi] - u[times + lo]))
    else:
        T[row, 0] = _other_signal_value(t, u, side)


@njit(cache=True, error_model="numpy")
def _waveform_series(t: float, u, p: int, T, row: int, order: int) -> None:
    """Taylor coefficients of a waveform segment (:class:`~mcdea_sim.signals.Waveform`):
    ``dc(tau) + ac(tau) cos(theta(tau))`` with ``dc``, ``ac`` linear in a
    ramp and ``theta`` quadratic in a sweep (valid up to the next break)."""
    tau = t - u[p + 6]
    ramp = u[p + 7]
    w = waveform_weight(tau, ramp)
    ac = u[p + 5] + (u[p + 1] - u[p + 5]) * w
    ramping = 0.0 <= tau < ramp   # the series from t on: at the start the ramp begins
    dc_slope = (u[p] - u[p + 4]) / ramp if ramping else 0.0
    ac_slope = (u[p + 1] - u[p + 5]) / ramp if ramping else 0.0
    f0, rate, sweep_end = u[p + 2], u[p + 8], u[p + 9]
    theta0 = u[p + 3] + waveform_phase(tau, f0, rate, sweep_end)
    if tau < 0.0:
        theta1, theta2 = TWO_PI * f0, 0.0
    elif tau < sweep_end:
        theta1, theta2 = TWO_PI * (f0 + rate * tau), math.pi * rate
    else:
        theta1, theta2 = TWO_PI * (f0 + rate * sweep_end), 0.0
    # the coefficients of cos(theta) alone, then times ac + ac_slope * s (from the top down)
    _cos_of_quadratic(theta0, theta1, theta2, 1.0, T, row, order)
    T[row, 0] = math.cos(theta0)
    for k in range(order, 0, -1):
        T[row, k] = ac * T[row, k] + ac_slope * T[row, k - 1]
    T[row, 0] = waveform_value(t, u, p)
    if order >= 1:
        T[row, 1] += dc_slope


#: a break closer than this to the current time is the current one, s
BREAK_EPS = 1e-12


@njit(cache=True, error_model="numpy")
def signal_next_break(t: float, u, side: int) -> float:
    """The first time after ``t`` at which the command of ``side`` is not
    smooth (a step, a corner of a ramp or piecewise signal, the start and
    end of a chirp), s; ``inf`` for constant and cosine commands."""
    base = side * U_SIDE
    kind = u[base + U_KIND]
    p = base + U_PARAMS
    after = t + BREAK_EPS
    if kind == CHIRP:
        start = u[p + 4]
        if after < start:
            return start
        if after < start + u[p + 5]:
            return start + u[p + 5]
        return math.inf
    if kind == WAVEFORM:
        start = u[p + 6]
        brk = math.inf
        for end in (start, start + u[p + 7], start + u[p + 9]):
            if after < end < brk:
                brk = end
        return brk
    if kind == STEP:
        return u[p + 2] if after < u[p + 2] else math.inf
    if kind == RAMP:
        if after < u[p + 2]:
            return u[p + 2]
        if after < u[p + 3]:
            return u[p + 3]
        return math.inf
    if kind == PIECEWISE:
        n = int(u[p])
        times = int(u[p + 2])
        for i in range(n):
            if u[times + i] > after:
                return u[times + i]
        return math.inf
    return math.inf


# ---- reading the right-hand side ------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Value:
    """A value of the right-hand side. ``name``: the order-0 value (a local
    of the generated code or a literal). A number has ``row`` -1; a series
    keeps its coefficients of order >= 1 in ``T[row]``, times ``scale`` (a
    name; None: 1): adding a number or multiplying by one makes no new row."""
    name: str
    row: int = -1
    scale: str | None = None

    @property
    def series(self) -> bool:
        return self.row >= 0


@dataclasses.dataclass
class Op:
    """One series operation: ``kind``, its operands (``Value``s and names of
    numbers) and the row of its coefficients (``out2``: the cosine row of
    ``sincos``)."""
    kind: str
    out: Value
    args: tuple
    out2: Value | None = None


@dataclasses.dataclass
class Program:
    """The right-hand side as Taylor-mode code (see :func:`program`)."""
    n_states: int
    #: lines computing every value at order 0 (the guards among them, in the
    #: right-hand side's order)
    order0: list[str]
    #: series operations in order (coefficient k of each from lower ones)
    ops: list[Op]
    #: per state: the value of its derivative
    outputs: list[Value]
    #: rows of the signal series: (row, side)
    signals: list[tuple[int, int]]
    #: row of the time series (-1: time is used only through the signals)
    time_row: int
    #: rows of T
    n_rows: int

    def counts(self) -> dict[str, int]:
        """Series operations by kind (the cost of a step: the products,
        quotients and functions grow with the order squared, the rest with it)."""
        out: dict[str, int] = {}
        for op in self.ops:
            out[op.kind] = out.get(op.kind, 0) + 1
        return out


_MATH_UNARY = {"sqrt", "exp", "log", "sin", "cos"}
_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}


class _Reader:
    """Reads the statements of the right-hand side into order-0 lines and
    series operations."""

    def __init__(self, namespace: dict, n_states: int) -> None:
        self.namespace = namespace
        self.n_states = n_states
        self.order0: list[str] = []
        self.ops: list[Op] = []
        self.env: dict[str, Value] = {}
        self.rows = n_states          # rows 0..n-1: the states
        self.count = 0
        self.signals: dict[int, Value] = {}
        self.time: Value | None = None
        self.outputs: dict[int, Value] = {}
        self.memo: dict[tuple, Value] = {}

    # -- helpers
    def local(self, expr: str) -> str:
        key = ("number", expr)
        if key in self.memo:
            return self.memo[key].name
        self.count += 1
        name = f"v{self.count}"
        self.order0.append(f"{name} = {expr}")
        self.memo[key] = Value(name)
        return name

    def number(self, expr: str) -> Value:
        return Value(self.local(expr))

    def new_series(self, kind: str, expr0: str, args: tuple, key: tuple) -> Value:
        if key in self.memo:
            return self.memo[key]
        self.rows += 1
        value = Value(self.local(expr0), self.rows - 1)
        self.ops.append(Op(kind, value, args))
        self.memo[key] = value
        return value

    def scaled(self, a: Value, factor: str, expr0: str) -> Value:
        """``factor * a`` (``factor`` a number): the same row, another scale."""
        scale = factor if a.scale is None else self.local(f"{factor} * {a.scale}")
        return Value(self.local(expr0), a.row, scale)

    # -- statements
    def statements(self, body: list[ast.stmt], where: str) -> None:
        for stmt in body:
            self.statement(stmt, where)

    def statement(self, stmt: ast.stmt, where: str) -> None:
        text = " ".join(ast.unparse(stmt).split())
        if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1:
            target = stmt.targets[0]
            if isinstance(target, ast.Name):
                self.env[target.id] = self.expr(stmt.value, where)
                return
            if (isinstance(target, ast.Subscript) and isinstance(target.value, ast.Name)
                    and target.value.id == "dy"):
                index = _literal_index(target, where, text)
                self.outputs[index] = self.expr(stmt.value, where)
                return
            if isinstance(target, ast.Tuple) and isinstance(stmt.value, ast.Call):
                values = self.call(stmt.value, where, expect=len(target.elts))
                for elt, value in zip(target.elts, values):
                    if not isinstance(elt, ast.Name):
                        raise TaylorUnsupported(f"{where}: {text}")
                    self.env[elt.id] = value
                return
        if isinstance(stmt, ast.AugAssign) and isinstance(stmt.target, ast.Name):
            combined = ast.BinOp(left=ast.Name(stmt.target.id, ast.Load()), op=stmt.op,
                                 right=stmt.value)
            self.env[stmt.target.id] = self.expr(combined, where)
            return
        if isinstance(stmt, ast.If) and not stmt.orelse and len(stmt.body) == 1 \
                and isinstance(stmt.body[0], ast.Return):
            # a guard: the condition on the values at the point, as the rhs has it
            test = self.condition(stmt.test, where)
            code = stmt.body[0].value
            self.order0.append(f"if {test}:")
            self.order0.append(f"    return {ast.unparse(code)}")
            return
        if isinstance(stmt, ast.For) and _is_finiteness_check(stmt):
            return          # order 0 of every output is checked by the caller
        if isinstance(stmt, ast.Return):
            return
        if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
            return          # a docstring
        raise TaylorUnsupported(f"{where}: {text!r} is not smooth straight-line code "
                                "(a branch on the state, a loop or a clamp)")

    def condition(self, node: ast.expr, where: str) -> str:
        """A guard's condition as order-0 source (names mapped to locals)."""
        mapper = self

        class Rename(ast.NodeTransformer):
            def visit_Name(self, n):
                value = mapper.env.get(n.id)
                if value is not None:
                    return ast.copy_location(ast.Name(value.name, ast.Load()), n)
                return n

            def visit_Subscript(self, n):
                return ast.copy_location(ast.Name(mapper.expr(n, where).name, ast.Load()), n)

        return ast.unparse(Rename().visit(ast.parse(ast.unparse(node), mode="eval").body))

    # -- expressions
    def expr(self, node: ast.expr, where: str) -> Value:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) \
                and not isinstance(node.value, bool):
            return Value(repr(float(node.value)))
        if isinstance(node, ast.Name):
            if node.id in self.env:
                return self.env[node.id]
            if node.id == "t":
                if self.time is None:
                    self.rows += 1
                    self.time = Value("t", self.rows - 1)
                return self.time
            value = self.namespace.get(node.id)
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                return Value(repr(float(value)))
            raise TaylorUnsupported(f"{where}: unknown name {node.id!r}")
        if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name):
            index = _literal_index(node, where, ast.unparse(node))
            if node.value.id == "u":
                return self.number(f"u[{index}]")
            if node.value.id == "y":
                return Value(self.local(f"y[{index}]"), index)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            a = self.expr(node.operand, where)
            if not a.series:
                return self.number(f"-{a.name}")
            return self.scaled(a, "-1.0", f"-{a.name}")
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.UAdd):
            return self.expr(node.operand, where)
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            return self.binop(_BINOPS[type(node.op)], self.expr(node.left, where),
                              self.expr(node.right, where), node, where)
        if isinstance(node, ast.Call):
            return self.call(node, where, expect=1)[0]
        raise TaylorUnsupported(f"{where}: {ast.unparse(node)!r} is not an elementary operation")

    def binop(self, op: str, a: Value, b: Value, node: ast.expr, where: str) -> Value:
        expr0 = f"{a.name} {op} {b.name}"
        if not a.series and not b.series:
            return self.number(expr0)
        if op in "+-":
            if a.series and b.series:
                return self.new_series("add" if op == "+" else "sub", expr0, (a, b),
                                       (op, a, b))
            if a.series:
                return Value(self.local(expr0), a.row, a.scale)      # a number added
            return (Value(self.local(expr0), b.row, b.scale) if op == "+"
                    else self.scaled(b, "-1.0", expr0))
        if op == "*":
            if a.series and b.series:
                if a.row == b.row and a.scale == b.scale:
                    return self.new_series("square", expr0, (a,), ("sq", a))
                return self.new_series("mul", expr0, (a, b), ("*",) + tuple(sorted((a, b), key=repr)))
            s, v = (b, a) if a.series else (a, b)
            return self.scaled(v, s.name, expr0)
        if op == "/":
            if not b.series:
                return self.scaled(a, self.local(f"1.0 / {b.name}"), expr0)
            inv = self.local(f"1.0 / {b.name}")
            if not a.series:
                # s / b: the series of 1 / b, scaled
                unit = self.new_series("recip", f"1.0 / {b.name}", (b, inv), ("recip", b))
                return self.scaled(unit, a.name, expr0)
            return self.new_series("div", expr0, (a, b, inv), ("/", a, b))
        if op == "**":
            if b.series:
                raise TaylorUnsupported(f"{where}: {ast.unparse(node)!r}: a power with a "
                                        "state-dependent exponent")
            if b.name == "2.0":
                return self.new_series("square", f"{a.name} * {a.name}", (a,), ("sq", a))
            inv = self.local(f"1.0 / {a.name}")
            return self.new_series("pow", expr0, (a, b.name, inv), ("**", a, b.name))
        raise TaylorUnsupported(f"{where}: operator {op}")

    def call(self, node: ast.Call, where: str, expect: int) -> list[Value]:
        func = node.func
        text = ast.unparse(node)
        if isinstance(func, ast.Attribute) and isinstance(func.value, ast.Name) \
                and func.value.id == "math" and func.attr in _MATH_UNARY and len(node.args) == 1:
            a = self.expr(node.args[0], where)
            expr0 = f"math.{func.attr}({a.name})"
            if not a.series:
                return [self.number(expr0)]
            if func.attr == "sqrt":
                value = self.new_series("sqrt", expr0, (a,), ("sqrt", a))
                half = self.local(f"0.5 / {value.name}")
                op = next(o for o in self.ops if o.out == value)
                op.args = (a, half)
                return [value]
            if func.attr == "exp":
                return [self.new_series("exp", expr0, (a,), ("exp", a))]
            if func.attr == "log":
                inv = self.local(f"1.0 / {a.name}")
                return [self.new_series("log", expr0, (a, inv), ("log", a))]
            key = ("sincos", a)
            if key not in self.memo:
                sin = Value(self.local(f"math.sin({a.name})"), self.rows)
                cos = Value(self.local(f"math.cos({a.name})"), self.rows + 1)
                self.rows += 2
                self.ops.append(Op("sincos", sin, (a,), out2=cos))
                self.memo[key] = sin
                self.memo[("cos", a)] = cos
            return [self.memo[key] if func.attr == "sin" else self.memo[("cos", a)]]
        if isinstance(func, ast.Name) and func.id == "signal_value":
            side = node.args[2]
            if not (isinstance(side, ast.Constant) and isinstance(side.value, int)):
                raise TaylorUnsupported(f"{where}: {text}")
            if side.value not in self.signals:
                self.rows += 1
                row = self.rows - 1
                self.signals[side.value] = Value(self.local(f"T[{row}, 0]"), row)
            return [self.signals[side.value]]
        if isinstance(func, ast.Name):
            target = self.namespace.get(func.id)
            py = getattr(target, "py_func", None)
            if py is not None:
                return self.inline(py, node, where, expect)
        raise TaylorUnsupported(f"{where}: call {text!r} has no Taylor series")

    def inline(self, py, node: ast.Call, where: str, expect: int) -> list[Value]:
        """A compiled helper's body, read from its Python source, with its
        arguments bound (its own calls resolved in its module)."""
        tree = ast.parse(textwrap.dedent(inspect.getsource(py)))
        fdef = tree.body[0]
        params = [a.arg for a in fdef.args.args]
        args = [self.expr(a, where) for a in node.args]
        saved_env, saved_ns = self.env, self.namespace
        self.env = dict(zip(params, args))
        self.namespace = {**py.__globals__}
        here = f"{where} -> {py.__name__}"
        try:
            for stmt in fdef.body:
                if isinstance(stmt, ast.Return):
                    value = stmt.value
                    elts = value.elts if isinstance(value, ast.Tuple) else [value]
                    results = [self.expr(e, here) for e in elts]
                    if len(results) != expect:
                        raise TaylorUnsupported(f"{here}: returns {len(results)} values")
                    return results
                if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
                    continue
                if isinstance(stmt, ast.If):
                    raise TaylorUnsupported(f"{here}: {ast.unparse(stmt.test)!r}: a branch")
                self.statement(stmt, here)
        finally:
            self.env, self.namespace = saved_env, saved_ns
        raise TaylorUnsupported(f"{here}: no return")


def _literal_index(node: ast.Subscript, where: str, text: str) -> int:
    index = node.slice
    if isinstance(index, ast.Constant) and isinstance(index.value, int):
        return index.value
    raise TaylorUnsupported(f"{where}: {text}: an index that is not a number")


def _is_finiteness_check(stmt: ast.For) -> bool:
    return "isfinite" in ast.unparse(stmt)


def _live_ops(ops: list[Op], outputs: list[Value]) -> list[Op]:
    """The operations the outputs need (the others only served order 0)."""
    needed = {v.row for v in outputs if v.series}
    live = []
    for op in reversed(ops):
        rows = {op.out.row} | ({op.out2.row} if op.out2 is not None else set())
        if rows & needed:
            live.append(op)
            for arg in op.args:
                if isinstance(arg, Value) and arg.series:
                    needed.add(arg.row)
            if op.kind == "sincos":
                needed |= rows      # each of the pair needs the other
    return live[::-1]


def program(model) -> Program:
    """The Taylor-mode program of ``model``'s right-hand side (raises
    :class:`TaylorUnsupported` for what has no series)."""
    tree = ast.parse(model.source)
    rhs = next(f for f in tree.body if isinstance(f, ast.FunctionDef) and f.name == "rhs")
    namespace = dict(getattr(model, "namespace", {}) or {})
    reader = _Reader(namespace, int(model.n_states))
    reader.statements(rhs.body, "rhs")
    outputs = []
    for m in range(model.n_states):
        if m not in reader.outputs:
            raise TaylorUnsupported(f"rhs: dy[{m}] is not set")
        outputs.append(reader.outputs[m])
    return Program(int(model.n_states), reader.order0, _live_ops(reader.ops, outputs), outputs,
                   sorted((v.row, side) for side, v in reader.signals.items()),
                   reader.time.row if reader.time is not None else -1, reader.rows)


# ---- the numba side: order 0 ---------------------------------------------------------
def order0_source(prog: Program, name: str, z_targets: list[tuple[str, str]]) -> str:
    """Source of ``name(t, y, u, T, order) -> status``: the signals' series,
    every value at order 0 (returning a guard's code where one trips, or
    ``NONFINITE`` for a derivative that is not finite, as the right-hand side
    does), and the order-0 numbers the higher orders need into ``T``
    (``z_targets``: ``(target, local)``)."""
    body = [f"signal_series(t, u, {side}, T, {row}, order)" for row, side in prog.signals]
    body += prog.order0
    for out in prog.outputs:
        body += [f"if not math.isfinite({out.name}):", "    return NONFINITE"]
    body += [f"{target} = {local}" for target, local in z_targets]
    body.append("return 0")
    return "\n".join(["@jit_kernel", f"def {name}(t, y, u, T, order):"]
                     + [f"    {line}" for line in body]) + "\n"


__all__ = ["Program", "TaylorUnsupported", "fma", "order0_source", "program", "signal_next_break",
           "signal_series"]
