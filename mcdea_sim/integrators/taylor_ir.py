"""The orders 1..p of a Taylor program (``taylor_series``) as LLVM IR, every
order written out: a numba intrinsic that ``methods/taylor`` calls after
order 0.

Every coefficient of every intermediate series is an SSA value of straight
code (no loops: the sums over lower orders of all operations are
independent of each other, so a wide core runs them side by side, and
nothing is stored but the states' coefficients); ``p`` is the run-time
order, checked after each order. Written out in Python for numba the same
code takes minutes to compile; as IR it takes about a second.

``width`` > 1: the same code on vectors of ``width`` lanes (an ensemble's
trajectories in lockstep, ``methods/taylor``'s lanes loop): lane ``w`` of
every value is exactly what ``width`` 1 computes for it alone (the same
operations in the same order, each lane rounded as a scalar).

The program comes as a literal (:func:`spec_of`) so that the generated
kernel module can rebuild the intrinsic by name (numba's disk cache).

One module of about 600 lines because it is one code generator: every
operation's recurrence is written through the same SSA builder, value
names and vector width, and apart the pieces would only call each other.
"""

from __future__ import annotations

import ast
import math

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.core.errors import TypingError
from numba.extending import intrinsic

from .taylor_series import Program, Value


def _ref(name: str, slots: dict[str, int]) -> tuple:
    """An order-0 number: a literal, or its slot in ``Z``."""
    try:
        return ("c", float(name))
    except ValueError:
        if name not in slots:
            slots[name] = len(slots)
        return ("z", slots[name])


def _value(v: Value, slots: dict[str, int]) -> tuple:
    if not v.series:
        return ("n", _ref(v.name, slots))
    return ("v", v.row, _ref(v.name, slots), None if v.scale is None else _ref(v.scale, slots))


def spec_of(prog: Program) -> tuple[tuple, list[str]]:
    """``(spec, names)``: the program's orders 1.. as a literal, and the
    order-0 locals the caller puts in ``Z`` (slot ``i`` holds ``names[i]``)."""
    slots: dict[str, int] = {}
    ops = []
    for op in prog.ops:
        args = tuple(_value(a, slots) if isinstance(a, Value) else ("n", _ref(a, slots))
                     for a in op.args)
        out = _value(op.out, slots)
        out2 = _value(op.out2, slots) if op.out2 is not None else None
        ops.append((op.kind, out, out2, args))
    outputs = tuple(_value(v, slots) for v in prog.outputs)
    spec = (prog.n_states, tuple(ops), outputs, tuple(row for row, _ in prog.signals),
            prog.time_row)
    names = [None] * len(slots)
    for name, i in slots.items():
        names[i] = name
    return spec, names


class _Emitter:
    """Builds the IR of orders 1..max_order (see the module docstring)."""

    def __init__(self, builder: ir.IRBuilder, width: int, t_ptr, z_row: int, order, t_stride,
                 fma_fn, columns: int) -> None:
        self.b = builder
        self.width = width
        self.t_ptr = t_ptr
        self.z_row = z_row
        self.columns = columns
        self.order = order
        self.t_stride = t_stride          # elements between rows of T (lanes included)
        self.fma_fn = fma_fn
        self.double = ir.DoubleType()
        self.vtype = self.double if width == 1 else ir.VectorType(self.double, width)
        self.z_cache: dict[int, ir.Value] = {}
        self.coef: dict[int, dict[int, ir.Value]] = {}
        self.fixed: set[int] = set()
        self.time_row = -1

    # -- values
    def const(self, x: float) -> ir.Value:
        if self.width == 1:
            return ir.Constant(self.double, x)
        return ir.Constant(self.vtype, [ir.Constant(self.double, x)] * self.width)

    def _vptr(self, base, offset) -> ir.Value:
        ptr = self.b.gep(base, [offset])
        if self.width == 1:
            return ptr
        return self.b.bitcast(ptr, self.vtype.as_pointer())

    def num(self, ref: tuple | None) -> ir.Value | None:
        if ref is None:
            return None
        kind, x = ref
        if kind == "c":
            return self.const(x)
        if x not in self.z_cache:
            row, col = divmod(x, self.columns)
            self.z_cache[x] = self.b.load(self.t_address(self.z_row + row, col), align=8)
        return self.z_cache[x]

    def t_address(self, row: int, k: int) -> ir.Value:
        i64 = ir.IntType(64)
        offset = self.b.add(self.b.mul(ir.Constant(i64, row), self.t_stride),
                            ir.Constant(i64, k * self.width))
        return self._vptr(self.t_ptr, offset)

    def c(self, row: int, k: int) -> ir.Value:
        """Coefficient ``k`` >= 1 of ``row`` (unscaled)."""
        if row == self.time_row:
            return self.const(1.0 if k == 1 else 0.0)
        values = self.coef.setdefault(row, {})
        if k not in values:
            if row not in self.fixed:
                raise AssertionError(f"row {row} order {k} used before it is computed")
            values[k] = self.b.load(self.t_address(row, k), align=8)
        return values[k]

    def now(self, v: tuple, k: int) -> ir.Value:
        """Coefficient ``k`` of series ``v`` with its scale."""
        x = self.c(v[1], k)
        scale = self.num(v[3])
        return x if scale is None else self.b.fmul(scale, x)

    def scale_of(self, v: tuple) -> ir.Value:
        scale = self.num(v[3])
        return self.const(1.0) if scale is None else scale

    def fma(self, a, b, c) -> ir.Value:
        return self.b.call(self.fma_fn, [a, b, c])

    def sum_of(self, pairs) -> ir.Value:
        """``sum a b`` over ``pairs`` in order, each term fused into the sum."""
        acc = None
        for a, b in pairs:
            acc = self.b.fmul(a, b) if acc is None else self.fma(a, b, acc)
        return self.const(0.0) if acc is None else acc

    # -- one order of one operation
    def pairs(self, op: tuple, k: int) -> list[list]:
        """The sums over lower orders coefficient ``k`` of ``op`` needs: for
        each sum, its terms ``(a, b)`` in ``j`` order (``j`` = 1..k-1)."""
        kind, out, out2, args = op
        b = self.b
        c = out[1]
        jk = range(1, k)
        if kind in ("mul",):
            a, v = args
            return [[(lambda j=j, a=a, v=v: (self.c(a[1], j), self.c(v[1], k - j))) for j in jk]]
        if kind == "square":
            # sum_(j=1..k-1) a_j a_(k-j): twice the first half, and the middle term
            (a,) = args
            half = [(lambda j=j, a=a: (self.c(a[1], j), self.c(a[1], k - j)))
                    for j in range(1, (k + 1) // 2)]
            return [half]
        if kind in ("recip", "div"):
            v = args[-2]
            return [[(lambda j=j, v=v: (self.c(v[1], j), self.c(c, k - j))) for j in jk]]
        if kind == "pow":
            a, e = args[0], args[1][1]

            def term(j, a=a, e=e):
                factor = b.fsub(b.fmul(self.num(e), self.const(float(k - j))),
                                self.const(float(j)))
                return b.fmul(factor, self.c(a[1], k - j)), self.c(c, j)
            return [[(lambda j=j: term(j)) for j in jk]]
        if kind == "sqrt":
            return [[(lambda j=j: (self.c(c, j), self.c(c, k - j))) for j in jk]]
        if kind == "exp":
            (a,) = args
            return [[(lambda j=j, a=a: (b.fmul(self.const(float(j)), self.c(a[1], j)),
                                        self.c(c, k - j))) for j in jk]]
        if kind == "log":
            a = args[0]
            return [[(lambda j=j, a=a: (b.fmul(self.const(float(j)), self.c(c, j)),
                                        self.c(a[1], k - j))) for j in jk]]
        if kind == "sincos":
            (a,) = args
            s_row, c_row = c, out2[1]
            return [[(lambda j=j, a=a: (b.fmul(self.const(float(j)), self.c(a[1], j)),
                                        self.c(c_row, k - j))) for j in jk],
                    [(lambda j=j, a=a: (b.fmul(self.const(float(j)), self.c(a[1], j)),
                                        self.c(s_row, k - j))) for j in jk]]
        return []

    def finish(self, op: tuple, k: int, sums: list) -> None:
        """Coefficient ``k`` of ``op`` from its sums over lower orders and this
        order's coefficients of its operands."""
        kind, out, out2, args = op
        b = self.b
        c = out[1]
        rk = self.const(1.0 / k)
        acc = sums[0] if sums else None
        if kind in ("add", "sub"):
            x, y = self.now(args[0], k), self.now(args[1], k)
            value = b.fadd(x, y) if kind == "add" else b.fsub(x, y)
        elif kind == "mul":
            a, v = args
            if a[3] is not None or v[3] is not None:
                acc = b.fmul(b.fmul(self.scale_of(a), self.scale_of(v)), acc)
            acc = self.fma(self.num(a[2]), self.now(v, k), acc)
            value = self.fma(self.now(a, k), self.num(v[2]), acc)
        elif kind == "square":
            (a,) = args
            acc = b.fadd(acc, acc)
            if k % 2 == 0:
                mid = self.c(a[1], k // 2)
                acc = self.fma(mid, mid, acc)
            if a[3] is not None:
                sa = self.num(a[3])
                acc = b.fmul(b.fmul(sa, sa), acc)
            value = self.fma(b.fmul(self.const(2.0), self.num(a[2])), self.now(a, k), acc)
        elif kind in ("recip", "div"):
            v, inv = args[-2], self.num(args[-1][1])
            acc = b.fmul(self.scale_of(v), self.fma(self.c(v[1], k), self.num(out[2]), acc))
            top = (b.fsub(self.now(args[0], k), acc) if kind == "div"
                   else b.fsub(self.const(0.0), acc))
            value = b.fmul(top, inv)
        elif kind == "pow":
            a, e, inv = args[0], self.num(args[1][1]), self.num(args[2][1])
            acc = self.fma(b.fmul(b.fmul(e, self.const(float(k))), self.c(a[1], k)),
                           self.num(out[2]), acc)
            value = b.fmul(b.fmul(acc, b.fmul(self.scale_of(a), inv)), rk)
        elif kind == "sqrt":
            a, half = args[0], self.num(args[1][1])
            value = b.fmul(b.fsub(self.now(a, k), acc), half)
        elif kind == "exp":
            (a,) = args
            acc = self.fma(b.fmul(self.const(float(k)), self.c(a[1], k)), self.num(out[2]), acc)
            value = b.fmul(b.fmul(acc, self.scale_of(a)), rk)
        elif kind == "log":
            a, inv = args[0], self.num(args[1][1])
            value = b.fmul(b.fmul(self.scale_of(a), b.fsub(self.c(a[1], k), b.fmul(acc, rk))), inv)
        elif kind == "sincos":
            (a,) = args
            c_row = out2[1]
            acc_s, acc_c = sums
            w = b.fmul(self.const(float(k)), self.c(a[1], k))
            sa = self.scale_of(a)
            cos_k = b.fmul(b.fmul(self.fma(w, self.num(out[2]), acc_c), sa), rk)
            self.coef.setdefault(c_row, {})[k] = b.fsub(self.const(0.0), cos_k)
            value = b.fmul(b.fmul(self.fma(w, self.num(out2[2]), acc_s), sa), rk)
        else:
            raise AssertionError(kind)
        self.coef.setdefault(c, {})[k] = value

    def sums(self, ops, k: int) -> list[list]:
        """Every operation's sums over lower orders, written term by term
        across the operations (``j`` outer): independent chains side by side
        in the code, so the core's scheduler finds them ready."""
        plans = [self.pairs(op, k) for op in ops]
        chains = [(i, s, terms) for i, plan in enumerate(plans) for s, terms in enumerate(plan)]
        accs: dict[tuple[int, int], ir.Value] = {}
        for j in range(k - 1):
            for i, s, terms in chains:
                if j >= len(terms):
                    continue
                a, v = terms[j]()
                key = (i, s)
                accs[key] = self.b.fmul(a, v) if key not in accs else self.fma(a, v, accs[key])
        out = []
        for i, plan in enumerate(plans):
            out.append([accs.get((i, s), self.const(0.0)) for s in range(len(plan))])
        return out

    def run(self, spec: tuple, max_order: int, fn: ir.Function) -> None:
        n_states, ops, outputs, fixed_rows, time_row = spec
        self.fixed = set(fixed_rows)
        self.time_row = time_row
        b = self.b
        # g[m]: coefficient k - 1 of state m's derivative
        g = []
        for out in outputs:
            g.append(self.num(out[2]) if out[0] == "v" else self.num(out[1]))
        done = fn.append_basic_block("done")
        for k in range(1, max_order + 1):
            rk = self.const(1.0 / k)
            for m in range(n_states):
                x = b.fmul(g[m], rk)
                self.coef.setdefault(m, {})[k] = x
                b.store(x, self.t_address(m, k), align=8)
            more = fn.append_basic_block(f"order{k + 1}")
            last = ir.Constant(self.order.type, k)
            b.cbranch(b.icmp_signed("<=", self.order, last), done, more)
            b.position_at_end(more)
            if k == max_order:
                b.branch(done)
                break
            sums = self.sums(ops, k)
            for op, op_sums in zip(ops, sums):
                self.finish(op, k, op_sums)
            for m, out in enumerate(outputs):
                g[m] = self.now(out, k) if out[0] == "v" else self.const(0.0)
        b.position_at_end(done)


def z_slot(i: int, columns: int, z_row: int) -> tuple[int, int]:
    """Where slot ``i`` of the order-0 numbers is in ``T``: ``(row, column)``."""
    row, col = divmod(i, columns)
    return z_row + row, col


def make_series(spec: tuple, max_order: int, z_row: int, width: int = 1):
    """The intrinsic ``series(T, order)``: orders 1..min(order, max_order) of
    the program ``spec`` into the states' rows of ``T`` (C-contiguous, shape
    ``(rows, max_order + 1)``, or ``(rows, max_order + 1, width)``), from the
    order-0 numbers the caller left in ``T`` from row ``z_row`` on
    (:func:`z_slot`) and the signals' rows."""
    columns = max_order + 1

    @intrinsic
    def series(typingctx, T, order):
        ndim = 2 if width == 1 else 3
        if not isinstance(T, types.Array) or T.dtype != types.float64 or T.layout != "C" \
                or T.ndim != ndim:
            raise TypingError(f"taylor series: T must be a C-contiguous {ndim}-d float64 array")
        if not isinstance(order, types.Integer):
            raise TypingError("taylor series: order must be an integer")
        sig = types.void(T, order)

        def codegen(context, builder, signature, args):
            t_arr = context.make_array(signature.args[0])(context, builder, args[0])
            t_stride = builder.mul(cgutils.unpack_tuple(builder, t_arr.shape)[1],
                                   ir.Constant(ir.IntType(64), width))
            double = ir.DoubleType()
            vtype = double if width == 1 else ir.VectorType(double, width)
            name = "llvm.fma.f64" if width == 1 else f"llvm.fma.v{width}f64"
            fma_fn = builder.module.globals.get(name)
            if fma_fn is None:
                fma_fn = ir.Function(builder.module, ir.FunctionType(vtype, [vtype] * 3), name)
            order_value = builder.sext(args[1], ir.IntType(64)) \
                if args[1].type.width < 64 else args[1]
            emitter = _Emitter(builder, width, t_arr.data, z_row, order_value, t_stride,
                               fma_fn, columns)
            emitter.run(spec, max_order, builder.function)
            return context.get_dummy_value()

        return sig, codegen

    return series




# ---- order 0 on vectors ------------------------------------------------------------------
#: LLVM intrinsics of the math functions the right-hand side may call (numba
#: lowers math.* and ** to the same, so one lane equals the scalar code)
_MATH_INTRINSICS = {"sqrt": "llvm.sqrt", "exp": "llvm.exp", "log": "llvm.log",
                    "sin": "llvm.sin", "cos": "llvm.cos"}


class _PointEmitter:
    """IR of the order-0 lines of a Taylor program (``Program.order0``) on
    vectors of ``width`` lanes: guards become per-lane codes (the first that
    trips, as the scalar code returns at it), then the derivatives' check for
    finite values, then the order-0 numbers of the higher orders into ``T``."""

    def __init__(self, builder, width: int, load_u, load_y, load_t, t_address, codes: dict):
        self.b = builder
        self.width = width
        self.double = ir.DoubleType()
        self.vtype = self.double if width == 1 else ir.VectorType(self.double, width)
        self.load_u, self.load_y, self.load_t, self.t_address = load_u, load_y, load_t, t_address
        self.codes = codes
        self.values: dict[str, ir.Value] = {}
        self.status = self.const(0.0)

    def const(self, x: float):
        if self.width == 1:
            return ir.Constant(self.double, x)
        return ir.Constant(self.vtype, [ir.Constant(self.double, x)] * self.width)

    def intrinsic(self, name: str, args):
        module = self.b.module
        suffix = "f64" if self.width == 1 else f"v{self.width}f64"
        full = f"{name}.{suffix}"
        fn = module.globals.get(full)
        if fn is None:
            fn = ir.Function(module, ir.FunctionType(self.vtype, [self.vtype] * len(args)), full)
        return self.b.call(fn, args)

    def expr(self, node):
        b = self.b
        if isinstance(node, ast.Constant):
            return self.const(float(node.value))
        if isinstance(node, ast.Name):
            if node.id in self.values:
                return self.values[node.id]
            if node.id in self.codes:
                return self.const(float(self.codes[node.id]))
            raise TaylorIRError(f"order 0: unknown name {node.id!r}")
        if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name):
            index = node.slice
            if node.value.id == "u":
                return self.load_u(index.value)
            if node.value.id == "y":
                return self.load_y(index.value)
            if node.value.id == "T":
                row, col = (e.value for e in index.elts)
                return b.load(self.t_address(row, col), align=8)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return b.fneg(self.expr(node.operand))
        if isinstance(node, ast.BinOp):
            x, y = self.expr(node.left), self.expr(node.right)
            if isinstance(node.op, ast.Add):
                return b.fadd(x, y)
            if isinstance(node.op, ast.Sub):
                return b.fsub(x, y)
            if isinstance(node.op, ast.Mult):
                return b.fmul(x, y)
            if isinstance(node.op, ast.Div):
                return b.fdiv(x, y)
            if isinstance(node.op, ast.Pow):
                return self.intrinsic("llvm.pow", [x, y])
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
                and node.func.attr in _MATH_INTRINSICS and len(node.args) == 1:
            return self.intrinsic(_MATH_INTRINSICS[node.func.attr], [self.expr(node.args[0])])
        raise TaylorIRError(f"order 0: {ast.unparse(node)!r} not written as IR")

    def condition(self, node):
        """A guard's test as a per-lane mask (i1 or <width x i1>)."""
        b = self.b
        if isinstance(node, ast.Compare) and len(node.ops) == 1:
            ops = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==",
                   ast.NotEq: "!="}
            op = ops[type(node.ops[0])]
            # ordered predicates, as Python's: a NaN compares false (but != true)
            cmp = b.fcmp_unordered if op == "!=" else b.fcmp_ordered
            return cmp(op, self.expr(node.left), self.expr(node.comparators[0]))
        if isinstance(node, ast.BoolOp):
            masks = [self.condition(v) for v in node.values]
            out = masks[0]
            for m in masks[1:]:
                out = b.and_(out, m) if isinstance(node.op, ast.And) else b.or_(out, m)
            return out
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            return b.not_(self.condition(node.operand))
        raise TaylorIRError(f"order 0: guard {ast.unparse(node)!r} not written as IR")

    def trip(self, mask, code: float) -> None:
        """Lanes where ``mask`` holds and nothing has tripped yet get ``code``."""
        b = self.b
        clear = b.fcmp_ordered("==", self.status, self.const(0.0))
        self.status = b.select(b.and_(mask, clear), self.const(code), self.status)

    def run(self, lines: list[str]) -> None:
        tree = ast.parse("\n".join(lines))
        for stmt in tree.body:
            if isinstance(stmt, ast.Assign):
                self.values[stmt.targets[0].id] = self.expr(stmt.value)
            elif isinstance(stmt, ast.If):
                value = stmt.body[0].value
                code = (self.codes[value.id] if isinstance(value, ast.Name)
                        else ast.literal_eval(value))
                self.trip(self.condition(stmt.test), float(code))
            else:
                raise TaylorIRError(f"order 0: {ast.unparse(stmt)!r} not written as IR")

    def finite(self, name: str) -> None:
        """NONFINITE where the derivative ``name`` is not finite."""
        b = self.b
        x = self.values[name] if name in self.values else self.expr(ast.parse(name, mode="eval").body)
        magnitude = self.intrinsic("llvm.fabs", [x])
        ok = b.fcmp_ordered("<", magnitude, self.const(math.inf))
        self.trip(b.not_(ok), float(self.codes["NONFINITE"]))


class TaylorIRError(RuntimeError):
    """A line of order 0 the IR writer does not know (the method then runs it in numba)."""


def make_point(order0: list[str], outputs: list[str], z_names: list[str], z_row: int,
               max_order: int, codes: dict, width: int = 1, t_row: int = -1,
               u_slots: dict | None = None):
    """The intrinsic of order 0 (``Program.order0``) at given states, on
    ``width`` lanes:

    - ``width`` 1: ``point(T, y, u) -> status`` (float): the values at
      ``(t, y)`` (``t`` through the signals' rows of ``T``, which the caller
      fills, and ``T[t_row, 0]``), the guard code where one trips, else NONFINITE where a
      derivative (``outputs``: names) is not finite, else 0; the order-0
      numbers ``z_names`` into ``T`` from row ``z_row`` (see :func:`z_slot`).
    - ``width`` > 1: ``point(TV, Y, U, first, last, status)``: the same for
      the lanes ``first..first+width-1`` of the rows of ``Y`` and ``U``
      (rows past ``last - 1`` repeat that one), lane ``w`` in
      ``TV[..., w]``, the codes into ``status[first + w]``; with ``u_slots``
      (index of ``u`` -> (row, column) of ``TV``) the inputs are read from
      there, where the caller put each lane's once a call (``U`` unread).

    Every operation is the scalar code's on each lane (``math`` functions
    and ``**`` as the LLVM intrinsics numba calls), so a lane of a vector
    gets what one lane alone gets.
    """
    columns = max_order + 1
    i64 = ir.IntType(64)

    def element(builder, arr, ty, *indices):
        """Pointer to a double of a numba array from its strides (any layout)."""
        strides = cgutils.unpack_tuple(builder, arr.strides)
        offset = ir.Constant(i64, 0)
        for index, stride in zip(indices, strides):
            offset = builder.add(offset, builder.mul(index, stride))
        raw = builder.ptrtoint(arr.data, i64)
        return builder.inttoptr(builder.add(raw, offset), ir.DoubleType().as_pointer())

    def typing(args):
        T = args[0]
        # one lane: any layout (a lane's slice of a group's workspace); vectors: C
        if not isinstance(T, types.Array) or T.ndim != (2 if width == 1 else 3) \
                or (width > 1 and T.layout != "C"):
            raise TypingError(f"taylor point: T must be a {2 if width == 1 else 3}-d "
                              f"(C-contiguous for lanes) array, not {T}")
        if width == 1:
            return types.float64(*args)
        return types.void(*args)

    def codegen(context, builder, signature, cargs):
        t_arr = context.make_array(signature.args[0])(context, builder, cargs[0])
        t_stride = builder.mul(cgutils.unpack_tuple(builder, t_arr.shape)[1],
                               ir.Constant(i64, width))
        double = ir.DoubleType()
        vtype = double if width == 1 else ir.VectorType(double, width)

        def t_address(row, col):
            if width == 1:
                return element(builder, t_arr, double, ir.Constant(i64, row),
                               ir.Constant(i64, col))
            offset = builder.add(builder.mul(ir.Constant(i64, row), t_stride),
                                 ir.Constant(i64, col * width))
            return builder.bitcast(builder.gep(t_arr.data, [offset]), vtype.as_pointer())

        if width == 1:
            y_arr = context.make_array(signature.args[1])(context, builder, cargs[1])
            u_arr = context.make_array(signature.args[2])(context, builder, cargs[2])

            def load_y(i):
                return builder.load(element(builder, y_arr, double, ir.Constant(i64, i)))

            def load_u(i):
                return builder.load(element(builder, u_arr, double, ir.Constant(i64, i)))
        else:
            y_arr = context.make_array(signature.args[1])(context, builder, cargs[1])
            u_arr = context.make_array(signature.args[2])(context, builder, cargs[2])
            first = builder.sext(cargs[3], i64) if cargs[3].type.width < 64 else cargs[3]
            last = builder.sext(cargs[4], i64) if cargs[4].type.width < 64 else cargs[4]
            rows = []
            for w in range(width):
                r = builder.add(first, ir.Constant(i64, w))
                past = builder.icmp_signed(">=", r, last)
                rows.append(builder.select(past, builder.sub(last, ir.Constant(i64, 1)), r))

            def gather(arr, i):
                vec = ir.Constant(vtype, ir.Undefined)
                for w, r in enumerate(rows):
                    x = builder.load(element(builder, arr, double, r, ir.Constant(i64, i)))
                    vec = builder.insert_element(vec, x, ir.Constant(ir.IntType(32), w))
                return vec

            def load_y(i):
                return gather(y_arr, i)

            def load_u(i):
                if u_slots is not None:
                    return builder.load(t_address(*u_slots[i]), align=8)
                return gather(u_arr, i)

        emitter = _PointEmitter(builder, width, load_u, load_y, None, t_address, codes)
        if t_row >= 0:
            emitter.values["t"] = builder.load(t_address(t_row, 0), align=8)
        emitter.run(order0)
        for name in outputs:
            emitter.finite(name)
        for i, name in enumerate(z_names):
            row, col = z_slot(i, columns, z_row)
            value = emitter.values[name] if name in emitter.values else \
                emitter.expr(ast.parse(name, mode="eval").body)
            builder.store(value, t_address(row, col), align=8)
        if width == 1:
            return emitter.status
        s_arr = context.make_array(signature.args[5])(context, builder, cargs[5])
        for w, r in enumerate(rows[:width]):
            lane = builder.extract_element(emitter.status, ir.Constant(ir.IntType(32), w))
            real = builder.add(first, ir.Constant(i64, w))
            inside = builder.icmp_signed("<", real, last)
            with builder.if_then(inside):
                builder.store(lane, element(builder, s_arr, double, real))
        return context.get_dummy_value()

    if width == 1:
        @intrinsic
        def point(typingctx, T, y, u):
            return typing((T, y, u)), codegen
    else:
        @intrinsic
        def point(typingctx, T, Y, U, first, last, status):
            return typing((T, Y, U, first, last, status)), codegen
    return point


__all__ = ["TaylorIRError", "make_point", "make_series", "spec_of", "z_slot"]
