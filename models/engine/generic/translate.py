"""Brian2's own statements of a code object, as rows of the generic kernel's programs.

Brian2 writes every object's code as abstract code (``_cond = v > v_th``, ``v = v_r``, the state
updater's integration step, ``v_post += w``), which its optimiser
(:func:`brian2.codegen.translation.make_statements`) splits into scalar statements (the
loop-invariant ``_lio_*`` values) and vector statements, with the two branches of every
expression that reads a boolean (``not_refractory``). Brian2's NumPy target evaluates exactly
those: the scalar ones once with NumPy, the vector ones per element (a boolean's branches with
``numpy.where``; a conditional write where the condition holds; ``+=`` on a postsynaptic
variable with ``numpy.add.at``, one event after another). This module does the same: the scalar
statements and every sub-expression of constants (values nothing writes during the run) are
evaluated here with NumPy, the rest becomes kernel rows, one IEEE operation per node of the
expression tree, in the tree's order.

What it cannot translate it refuses with :class:`models.engine.common.GenericEngineError`
naming the object and the term: a random number (``rand()``, ``randn()``), an unknown function,
a write to a shared variable. Synaptic statements run as Brian2's NumPy target runs them: each
over all events due, or, where a statement writes a pre- or postsynaptic variable that it or an
earlier statement reads, all statements event by event (``per_event``); a ``=`` on a
postsynaptic variable that several events write leaves the last event's value, as NumPy's
indexed assignment does.
"""

import ast

import brian2 as b2
import numpy as np
from brian2.codegen.translation import make_statements
from brian2.core.functions import Function
from brian2.core.variables import ArrayVariable, Constant
from brian2.input.binomial import BinomialFunction
from brian2.parsing.rendering import NumpyNodeRenderer
from brian2.utils.stringtools import get_identifiers

from models.engine.common import GenericEngineError

from .kernel import (F_BOOL, F_INT, I_ABS, I_ACC_ADD, I_ACC_DIV, I_ACC_MUL, I_ACC_SUB, I_ADD, I_AND, I_CEIL, I_CLIP,
                     I_DIV, I_EQ, I_EXP, I_FLOOR, I_FLOORDIV, I_GE, I_GT, I_LE, I_LOG, I_LT, I_MOD, I_MOV, I_MUL, I_NE,
                     I_NEG, I_NOT, I_OR, I_POW, I_SELECT, I_SQRT, I_STORE, I_SUB, I_TIMESTEP, I_TRUNC, K_MAIN,
                     K_POST, K_PRE, K_REG, K_SCALAR, STEP_CELL, T_CELL)

__all__ = ["Memory", "Const", "Live", "ProgramBuilder", "code_statements", "variable_key"]

_BINARY = {ast.Add: I_ADD, ast.Sub: I_SUB, ast.Mult: I_MUL, ast.Div: I_DIV, ast.FloorDiv: I_FLOORDIV,
           ast.Mod: I_MOD, ast.Pow: I_POW}
_COMPARE = {ast.Lt: I_LT, ast.LtE: I_LE, ast.Gt: I_GT, ast.GtE: I_GE, ast.Eq: I_EQ, ast.NotEq: I_NE}
_NUMPY_BINARY = {I_ADD: np.add, I_SUB: np.subtract, I_MUL: np.multiply, I_DIV: np.true_divide,
                 I_FLOORDIV: np.floor_divide, I_MOD: np.mod, I_POW: np.power, I_LT: np.less, I_LE: np.less_equal,
                 I_GT: np.greater, I_GE: np.greater_equal, I_EQ: np.equal, I_NE: np.not_equal,
                 I_AND: np.logical_and, I_OR: np.logical_or}
_FUNCTIONS = {"exp": (I_EXP, np.exp), "log": (I_LOG, np.log), "sqrt": (I_SQRT, np.sqrt), "abs": (I_ABS, np.abs),
              "floor": (I_FLOOR, np.floor), "ceil": (I_CEIL, np.ceil), "int": (I_TRUNC, np.int32)}
_ACCUMULATE = {"+=": I_ACC_ADD, "-=": I_ACC_SUB, "*=": I_ACC_MUL, "/=": I_ACC_DIV}


def variable_key(var):
    """``owner.name`` of a Brian2 array variable (a subgroup's variables are its parent's)."""
    return f"{var.owner.name}.{var.name}"


def code_statements(codeobj, abstract_code):
    """Brian2's (scalar, vector) statements of ``abstract_code`` for ``codeobj``'s variables."""
    return make_statements(abstract_code, codeobj.variables, np.float64)


class Memory:
    """The kernel's flat float64 memory: variables, constants and folded arrays, by key."""

    def __init__(self):
        self.chunks = [np.zeros(2)]  # T_CELL, STEP_CELL
        self.size = 2
        self.bases = {}
        self.scalars = {}

    def add(self, key, values):
        values = np.asarray(values, dtype=np.float64).ravel()
        base = self.size
        self.chunks.append(values.copy())
        self.size += values.size
        if key is not None:
            self.bases[key] = (base, values.size)
        return base

    def scalar(self, value):
        value = float(value)
        key = np.float64(value).tobytes()
        if key not in self.scalars:
            self.scalars[key] = self.add(None, [value])
        return self.scalars[key]

    def array(self):
        return np.concatenate(self.chunks)


class Const:
    """A value known before the run: a scalar or one value per element of the domain."""

    def __init__(self, value):
        self.value = value


class Live:
    """A value read during the run: (kind, address) of a memory operand, or a register."""

    def __init__(self, kind, x):
        self.kind, self.x = kind, x


class ProgramBuilder:
    """Rows of one program, over one domain.

    Parameters
    ----------
    owner : str
        Name of the Brian2 object, for messages.
    codeobj : brian2.CodeObject
        Brian2's NumPy code object of the statements (its variables and their indices).
    memory : Memory
    written : set of str
        Keys (:func:`variable_key`) of the variables anything writes during the run.
    domain : {"neurons", "spikes", "events"}
        What the elements are: every neuron of a group, the neurons that spiked, the synaptic
        events due (each element's index is then a global synapse number).
    syn_base : int
        First global synapse number of the pathway (``"events"``).
    pre, post : numpy.ndarray
        Presynaptic and postsynaptic index of each synapse of the pathway (``"events"``).
    external : dict
        Function name → (kind, address) of a per-step external table (a PoissonInput's counts).
    """

    def __init__(self, owner, codeobj, memory, written, domain, syn_base=0, pre=None, post=None, external=None,
                 n=0):
        self.owner, self.codeobj, self.memory, self.written = owner, codeobj, memory, written
        self.domain, self.syn_base, self.pre, self.post = domain, syn_base, pre, post
        self.external = external or {}
        self.n = n
        self.rows = []
        self.n_regs = 0
        self.env = {}
        self.per_event = False
        self.writes_pre = False

    # -------------------------------------------------------------- helpers
    def refuse(self, term, why):
        raise GenericEngineError(f"compile_network: {self.owner}: {term!r} {why}")

    def _reg(self):
        self.n_regs += 1
        return self.n_regs - 1

    def _emit(self, op, dst=0, a=(K_SCALAR, 0), b=(K_SCALAR, 0), c=(-1, 0)):
        self.rows.append((op, dst, a[0], a[1], b[0], b[1], c[0], c[1]))

    def operand(self, value):
        """(kind, address) of a value; a constant array is stored once in memory."""
        if isinstance(value, Live):
            return value.kind, value.x
        v = np.asarray(value.value, dtype=np.float64)
        if v.ndim == 0:
            return K_SCALAR, self.memory.scalar(float(v))
        base = self.memory.add(None, v)
        return K_MAIN, base - (self.syn_base if self.domain == "events" else 0)

    def to_reg(self, value):
        if isinstance(value, Live) and value.kind == K_REG:
            return value
        r = self._reg()
        self._emit(I_MOV, r, self.operand(value))
        return Live(K_REG, r)

    # -------------------------------------------------------------- names
    def _index_kind(self, name):
        index = self.codeobj.variable_indices[name]
        if index == "_idx":
            return K_MAIN
        if index == "0":
            return K_SCALAR
        if index == "_postsynaptic_idx":
            return K_POST
        if index == "_presynaptic_idx":
            return K_PRE
        self.refuse(name, f"is indexed by {index}, which the engine does not know")

    def _domain_values(self, var, kind):
        """A constant variable's value per element of the domain (None for scalars)."""
        values = np.asarray(var.get_value(), dtype=np.float64)
        if kind == K_SCALAR or var.scalar:
            return values.reshape(-1)[0]
        if kind == K_PRE:
            return values[self.pre]
        if kind == K_POST:
            return values[self.post]
        return values

    def name(self, name):
        if name in self.env:
            return self.env[name]
        if name in ("True", "False"):
            return Const(1.0 if name == "True" else 0.0)
        var = self.codeobj.variables.get(name)
        if var is None:
            self.refuse(name, "is not a variable of the code")
        if isinstance(var, Constant):
            return Const(float(var.get_value()))
        if not isinstance(var, ArrayVariable):
            self.refuse(name, f"is a {type(var).__name__}, which the engine does not read")
        if isinstance(var.owner, b2.Clock):
            if var.name == "t":
                return Live(K_SCALAR, T_CELL)
            if var.name == "timestep":
                return Live(K_SCALAR, STEP_CELL)
            return Const(float(np.asarray(var.get_value()).reshape(-1)[0]))
        kind = self._index_kind(name)
        key = variable_key(var)
        if key not in self.written:
            return Const(self._domain_values(var, kind))
        base, _ = self.memory.bases[key]
        if kind == K_MAIN and self.domain == "events":
            base -= self.syn_base
        return Live(kind, base)

    # -------------------------------------------------------------- expressions
    def expression(self, code):
        try:
            tree = ast.parse(code.strip(), mode="eval").body
        except SyntaxError:
            self.refuse(code, "is not an expression the engine parses")
        return self._node(tree, code)

    def _combine(self, op, args):
        if all(isinstance(a, Const) for a in args):
            values = [np.asarray(a.value, dtype=np.float64) for a in args]
            if op in _NUMPY_BINARY:
                out = _NUMPY_BINARY[op](values[0], values[1])
            elif op == I_NEG:
                out = np.negative(values[0])
            elif op == I_NOT:
                out = np.logical_not(values[0])
            elif op == I_TIMESTEP:
                out = np.array((values[0] + 1e-3 * values[1]) / values[1], dtype=np.int64)
            elif op == I_CLIP:
                out = np.clip(values[0], values[1], values[2])
            elif op == I_SELECT:
                out = np.where(values[0] != 0, values[1], values[2])
            else:
                out = {v[0]: v[1] for v in _FUNCTIONS.values()}[op](values[0])
            return Const(np.asarray(out, dtype=np.float64))
        r = self._reg()
        operands = [self.operand(a) for a in args] + [(-1, 0)] * (3 - len(args))
        self._emit(op, r, *operands)
        return Live(K_REG, r)

    def _node(self, node, code):
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, bool)):
            return Const(float(node.value))
        if isinstance(node, ast.Name):
            return self.name(node.id)
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            return self._combine(_BINARY[type(node.op)], [self._node(node.left, code), self._node(node.right, code)])
        if isinstance(node, ast.UnaryOp):
            value = self._node(node.operand, code)
            if isinstance(node.op, ast.USub):
                return self._combine(I_NEG, [value])
            if isinstance(node.op, ast.UAdd):
                return value
            if isinstance(node.op, ast.Not):
                return self._combine(I_NOT, [value])
        if isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in _COMPARE:
            return self._combine(_COMPARE[type(node.ops[0])],
                                 [self._node(node.left, code), self._node(node.comparators[0], code)])
        if isinstance(node, ast.BoolOp):
            op = I_AND if isinstance(node.op, ast.And) else I_OR
            value = self._node(node.values[0], code)
            for other in node.values[1:]:
                value = self._combine(op, [value, self._node(other, code)])
            return value
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            return self._call(node.func.id, node.args, code)
        self.refuse(code, f"has the term {ast.unparse(node)!r}, which the engine does not evaluate")

    def _call(self, fname, args, code):
        if fname in self.external:
            return Live(*self.external[fname])
        var = self.codeobj.variables.get(fname)
        if isinstance(var, BinomialFunction) or fname in ("rand", "randn", "poisson"):
            self.refuse(f"{fname}()", "draws random numbers during the run; the engine runs given inputs only "
                                      "(a PoissonGroup's or PoissonInput's draws are taken as inputs)")
        if isinstance(var, Function) and fname not in _FUNCTIONS and fname not in ("timestep", "clip"):
            self.refuse(f"{fname}(...)", "calls a function the engine does not know (a user function: host code)")
        values = [self._node(a, code) for a in args]
        if fname == "timestep" and len(values) == 2:
            return self._combine(I_TIMESTEP, values)
        if fname == "clip" and len(values) == 3:
            return self._combine(I_CLIP, values)
        if fname in _FUNCTIONS and len(values) == 1:
            return self._combine(_FUNCTIONS[fname][0], values)
        self.refuse(code, f"calls {fname} with {len(values)} arguments")

    # -------------------------------------------------------------- statements
    def scalar_statements(self, statements):
        """Evaluate the loop-invariant statements with NumPy, as Brian2's NumPy target does."""
        namespace = dict(self.codeobj.namespace)
        namespace["_numpy"] = np
        for name, var in self.codeobj.variables.items():
            if isinstance(var, ArrayVariable) and var.scalar and name not in namespace:
                namespace[name] = np.asarray(var.get_value()).reshape(-1)[0]
        renderer = NumpyNodeRenderer()
        for st in statements:
            expr = renderer.render_expr(st.expr)
            for word in ("rand(", "randn(", "binomial"):
                if word in expr:
                    self.refuse(st.expr, "draws random numbers (in a scalar statement)")
            try:
                value = eval(expr, namespace)
            except Exception as exc:  # noqa: BLE001 - reported by name
                self.refuse(st.expr, f"cannot be evaluated before the run ({type(exc).__name__}: {exc})")
            namespace[st.var] = value
            self.env[st.var] = Const(float(np.asarray(value, dtype=np.float64)))

    def _statement_value(self, st):
        booleans = getattr(st, "used_boolean_variables", None)
        branches = getattr(st, "boolean_simplified_expressions", None)
        if not booleans or not branches:
            return self.expression(st.expr)
        values = {key: self.expression(expr) for key, expr in branches.items()}

        def select(prefix, names):
            if not names:
                return values[tuple(prefix)]
            name, rest = names[0], names[1:]
            cond = self.name(name)
            yes = select(prefix + [(name, True)], rest)
            no = select(prefix + [(name, False)], rest)
            return self._combine(I_SELECT, [cond, yes, no])

        return select([], list(booleans))

    def vector_statements(self, statements, conditional=True):
        """Rows for Brian2's vector statements; ``conditional``: honour conditional writes."""
        if self.domain == "events":
            # Brian2's NumPy target runs each statement over all events, unless a statement writes
            # a pre- or postsynaptic variable that it or an earlier one reads: then it loops over
            # the events, all statements per event. The kernel does the same (per_event).
            used = set()
            indices = self.codeobj.variable_indices
            for st in statements:
                used |= {name for name in get_identifiers(st.expr) if indices.get(name, "_idx") != "_idx"}
                if st.var in used:
                    self.per_event = True
        for st in statements:
            value = self._statement_value(st)
            if st.op == ":=":
                # a temporary is a copy: a later write to a variable it came from must not change it
                self.env[st.var] = self.to_reg(value) if isinstance(value, Live) else value
                continue
            if st.var in self.env and st.var not in self.codeobj.variables:
                self.refuse(f"{st.var} {st.op} {st.expr}", "writes a temporary twice")
            var = self.codeobj.variables.get(st.var)
            if not isinstance(var, ArrayVariable) or isinstance(var.owner, b2.Clock):
                self.refuse(f"{st.var} {st.op} {st.expr}", "writes something that is not a state variable")
            kind = self._index_kind(st.var)
            if kind == K_SCALAR or var.scalar:
                self.refuse(f"{st.var} {st.op} {st.expr}", "writes a shared variable (one value for all neurons)")
            base, _ = self.memory.bases[variable_key(var)]
            self.writes_pre = self.writes_pre or kind == K_PRE
            if kind == K_MAIN and self.domain == "events":
                base -= self.syn_base  # a synaptic variable (plasticity), indexed by global synapse number
            target = (kind, base)
            cond = (-1, 0)
            cw = getattr(var, "conditional_write", None)
            if conditional and cw is not None and cw.name in self.codeobj.variables:
                cond_reg = self.to_reg(self.name(cw.name))
                cond = (K_REG, cond_reg.x)
            flags = F_BOOL if var.dtype == bool else (F_INT if np.issubdtype(var.dtype, np.integer) else 0)
            op = I_STORE if st.op == "=" else _ACCUMULATE.get(st.op)
            if op is None:
                self.refuse(f"{st.var} {st.op} {st.expr}", f"uses the operator {st.op}")
            self._emit(op, flags, target, self.operand(value), cond)

    def condition(self, name="_cond"):
        """The register that holds the temporary ``name`` (a threshold's condition)."""
        return self.to_reg(self.env[name]).x
