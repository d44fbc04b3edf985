"""The Numba kernel of the generic engine: one compiled interpreter for every network it runs.

A network is tables (:class:`models.engine.generic.engine.GenericNetwork` fills them); the kernel never changes.
Each step ``n`` (time ``t = n·dt``, as Brian2's clock computes it) runs the scheduled operations
in Brian2's order (:attr:`brian2.Network.sorted_objects`), each one of:

- ``OP_PROGRAM``: a program (rows of :data:`code`) over every neuron of a group (a state update,
  a compartment's own current decay, a PoissonInput's addition);
- ``OP_THRESHOLD``: a program whose last register is the spike condition, then the spikes
  (ascending index, as ``numpy.nonzero``), ``not_refractory = False`` and ``lastspike = t``
  where the group has them, and the record of the spikes;
- ``OP_RESET``: a program over the neurons that spiked in this step's threshold;
- ``OP_PATHWAY``: the spikes of the source's last threshold pushed into the pathway's queue
  (each at its synapses' delays, in spike then synapse order), then the events due now run the
  pathway's program in queue order (additions to a target one after another, as
  ``numpy.add.at`` adds them), statement by statement or, where Brian2 loops, event by event;
- ``OP_GIVEN``: the spikes of an input group in this step, from a table given before the run
  (a SpikeGeneratorGroup's own spikes, recorded or drawn Poisson spikes, host spikes), with the
  values of their payload variables.

A program row is ``(op, dst, kind_a, a, kind_b, b, kind_c, c)``; an operand is a register, a
memory cell, a memory array indexed by the element's index, by its synapse's presynaptic or
postsynaptic index, or a row of an external table (one row per step). Every arithmetic operation
is one IEEE double operation of the expression as Brian2's optimiser wrote it, in its order.
"""

import math

import numpy as np
from numba import njit

# operand kinds
K_REG, K_SCALAR, K_MAIN, K_PRE, K_POST, K_EXT = range(6)
# program operations
(I_MOV, I_ADD, I_SUB, I_MUL, I_DIV, I_FLOORDIV, I_MOD, I_POW, I_LT, I_LE, I_GT, I_GE, I_EQ, I_NE, I_AND, I_OR,
 I_NEG, I_NOT, I_TRUNC, I_EXP, I_LOG, I_SQRT, I_ABS, I_FLOOR, I_CEIL, I_TIMESTEP, I_CLIP, I_SELECT,
 I_STORE, I_ACC_ADD, I_ACC_SUB, I_ACC_MUL, I_ACC_DIV) = range(33)
#: store flags (the ``dst`` column of a store): cast to an integer, to a boolean
F_INT, F_BOOL = 1, 2
# scheduled operations
OP_PROGRAM, OP_THRESHOLD, OP_RESET, OP_PATHWAY, OP_GIVEN = range(5)
#: columns of the schedule table
S_OP, S_START, S_STOP, S_GROUP, S_PATHWAY, S_COND, S_LASTSPIKE, S_NOTREF = range(8)
#: columns of the group table: spike-space offset, size, recorded (1/0)
G_OFFSET, G_SIZE, G_RECORD = range(3)
#: columns of the pathway table
P_SOURCE, P_NSYN, P_PTRBASE, P_QBASE, P_NBINS, P_CAP, P_QNBASE = range(7)
#: memory cells the kernel writes every step
T_CELL, STEP_CELL = 0, 1


@njit(cache=True)
def _fetch(kind, x, m, index, contiguous, mem, regs, pre, post, ext, ext_row, buf):
    """Operand values of the ``m`` elements: a view where they lie in a row, else gathered into ``buf``."""
    if kind == K_REG:
        return regs[x, :m]
    if kind == K_SCALAR:
        value = mem[x]
        for k in range(m):
            buf[k] = value
        return buf[:m]
    if kind == K_MAIN:
        if contiguous:
            return mem[x:x + m]
        for k in range(m):
            buf[k] = mem[x + index[k]]
    elif kind == K_PRE:
        for k in range(m):
            buf[k] = mem[x + pre[index[k]]]
    elif kind == K_POST:
        for k in range(m):
            buf[k] = mem[x + post[index[k]]]
    else:
        if contiguous:
            return ext[x + ext_row:x + ext_row + m]
        for k in range(m):
            buf[k] = ext[x + ext_row + index[k]]
    return buf[:m]


@njit(cache=True)
def _store_row(flags, dst, value, cond, use_cond, m):
    """A plain store into one memory row ``dst`` (the elements 0..m-1 of a group): ``value`` (as a
    boolean where ``flags`` say so) where ``cond`` is not 0 (everywhere without ``use_cond``), in
    loops without a branch on the data, which the compiler vectorises."""
    if flags & F_BOOL:
        if use_cond:
            for k in range(m):
                dst[k] = (1.0 if value[k] != 0.0 else 0.0) if cond[k] != 0.0 else dst[k]
        else:
            for k in range(m):
                dst[k] = 1.0 if value[k] != 0.0 else 0.0
    elif use_cond:
        for k in range(m):
            dst[k] = value[k] if cond[k] != 0.0 else dst[k]
    else:
        for k in range(m):
            dst[k] = value[k]


@njit(cache=True)
def _store(op, flags, kind, x, m, index, contiguous, mem, pre, post, value, cond, use_cond):
    if op == I_STORE and kind == K_MAIN and contiguous and not flags & F_INT:
        _store_row(flags, mem[x:x + m], value, cond, use_cond, m)
        return
    for k in range(m):
        if use_cond and cond[k] == 0.0:
            continue
        if kind == K_SCALAR:
            at = x
        elif kind == K_MAIN:
            at = x + index[k]
        elif kind == K_PRE:
            at = x + pre[index[k]]
        else:
            at = x + post[index[k]]
        v = value[k]
        if op == I_ACC_ADD:
            v = mem[at] + v
        elif op == I_ACC_SUB:
            v = mem[at] - v
        elif op == I_ACC_MUL:
            v = mem[at] * v
        elif op == I_ACC_DIV:
            v = mem[at] / v
        if flags & F_BOOL:
            v = 1.0 if v != 0.0 else 0.0
        elif flags & F_INT:
            v = float(int(v))
        mem[at] = v


@njit(cache=True)
def _binary(op, out, x, y, m):
    if op == I_ADD:
        for k in range(m):
            out[k] = x[k] + y[k]
    elif op == I_SUB:
        for k in range(m):
            out[k] = x[k] - y[k]
    elif op == I_MUL:
        for k in range(m):
            out[k] = x[k] * y[k]
    elif op == I_DIV:
        for k in range(m):
            out[k] = x[k] / y[k]
    elif op == I_FLOORDIV:
        for k in range(m):
            out[k] = math.floor(x[k] / y[k])
    elif op == I_MOD:
        for k in range(m):
            out[k] = x[k] - y[k] * math.floor(x[k] / y[k])
    elif op == I_POW:
        for k in range(m):
            out[k] = x[k] ** y[k]
    elif op == I_LT:
        for k in range(m):
            out[k] = 1.0 if x[k] < y[k] else 0.0
    elif op == I_LE:
        for k in range(m):
            out[k] = 1.0 if x[k] <= y[k] else 0.0
    elif op == I_GT:
        for k in range(m):
            out[k] = 1.0 if x[k] > y[k] else 0.0
    elif op == I_GE:
        for k in range(m):
            out[k] = 1.0 if x[k] >= y[k] else 0.0
    elif op == I_EQ:
        for k in range(m):
            out[k] = 1.0 if x[k] == y[k] else 0.0
    elif op == I_NE:
        for k in range(m):
            out[k] = 1.0 if x[k] != y[k] else 0.0
    elif op == I_AND:
        for k in range(m):
            out[k] = 1.0 if (x[k] != 0.0 and y[k] != 0.0) else 0.0
    elif op == I_OR:
        for k in range(m):
            out[k] = 1.0 if (x[k] != 0.0 or y[k] != 0.0) else 0.0
    elif op == I_TIMESTEP:  # NumPy's int64 conversion truncates: np.trunc, the same integer, vectorised
        for k in range(m):
            out[k] = np.trunc((x[k] + 1e-3 * y[k]) / y[k])


@njit(cache=True)
def _unary(op, out, x, m):
    if op == I_MOV:
        for k in range(m):
            out[k] = x[k]
    elif op == I_NEG:
        for k in range(m):
            out[k] = -x[k]
    elif op == I_NOT:
        for k in range(m):
            out[k] = 1.0 if x[k] == 0.0 else 0.0
    elif op == I_TRUNC:
        for k in range(m):
            out[k] = float(int(x[k]))
    elif op == I_EXP:
        for k in range(m):
            out[k] = math.exp(x[k])
    elif op == I_LOG:
        for k in range(m):
            out[k] = math.log(x[k])
    elif op == I_SQRT:
        for k in range(m):
            out[k] = math.sqrt(x[k])
    elif op == I_ABS:
        for k in range(m):
            out[k] = abs(x[k])
    elif op == I_FLOOR:
        for k in range(m):
            out[k] = math.floor(x[k])
    elif op == I_CEIL:
        for k in range(m):
            out[k] = math.ceil(x[k])


@njit(cache=True)
def _with_scalar(op, out, x, value, m, scalar_first):
    """``x op value`` (``value op x`` when ``scalar_first``) for the common operations; False
    for the others (then the scalar is spread over a buffer)."""
    if op == I_ADD:
        for k in range(m):
            out[k] = value + x[k] if scalar_first else x[k] + value
    elif op == I_MUL:
        for k in range(m):
            out[k] = value * x[k] if scalar_first else x[k] * value
    elif op == I_SUB:
        if scalar_first:
            for k in range(m):
                out[k] = value - x[k]
        else:
            for k in range(m):
                out[k] = x[k] - value
    elif op == I_DIV:
        if scalar_first:
            for k in range(m):
                out[k] = value / x[k]
        else:
            for k in range(m):
                out[k] = x[k] / value
    elif op == I_GT or op == I_LT:
        if (op == I_GT) != scalar_first:  # x > value
            for k in range(m):
                out[k] = 1.0 if x[k] > value else 0.0
        else:  # x < value
            for k in range(m):
                out[k] = 1.0 if x[k] < value else 0.0
    elif op == I_GE or op == I_LE:
        if (op == I_GE) != scalar_first:  # x >= value
            for k in range(m):
                out[k] = 1.0 if x[k] >= value else 0.0
        else:  # x <= value
            for k in range(m):
                out[k] = 1.0 if x[k] <= value else 0.0
    else:
        return False
    return True


@njit(cache=True)
def _program(start, stop, code, m, index, contiguous, mem, regs, pre, post, ext, ext_row, bufs):
    """Run program rows ``start..stop`` over ``m`` elements whose indices are ``index[:m]``
    (``contiguous``: the indices are 0..m-1)."""
    if m == 0:
        return
    for r in range(start, stop):
        op = code[r, 0]
        dst = code[r, 1]
        ka, a, kb, b, kc, c = code[r, 2], code[r, 3], code[r, 4], code[r, 5], code[r, 6], code[r, 7]
        if op >= I_STORE:
            value = _fetch(kb, b, m, index, contiguous, mem, regs, pre, post, ext, ext_row, bufs[1])
            cond = regs[c, :m] if kc >= 0 else bufs[2, :m]
            _store(op, dst, ka, a, m, index, contiguous, mem, pre, post, value, cond, kc >= 0)
            continue
        out = regs[dst, :m]
        if (ka == K_SCALAR) != (kb == K_SCALAR) and op >= I_ADD and op <= I_NE:
            first = ka == K_SCALAR
            y = _fetch(ka if not first else kb, a if not first else b, m, index, contiguous, mem, regs, pre, post, ext,
                       ext_row, bufs[0])
            if _with_scalar(op, out, y, mem[a] if first else mem[b], m, first):
                continue
        x = _fetch(ka, a, m, index, contiguous, mem, regs, pre, post, ext, ext_row, bufs[0])
        if op == I_SELECT:
            y = _fetch(kb, b, m, index, contiguous, mem, regs, pre, post, ext, ext_row, bufs[1])
            z = _fetch(kc, c, m, index, contiguous, mem, regs, pre, post, ext, ext_row, bufs[2])
            for k in range(m):
                out[k] = y[k] if x[k] != 0.0 else z[k]
        elif op == I_CLIP:
            y = _fetch(kb, b, m, index, contiguous, mem, regs, pre, post, ext, ext_row, bufs[1])
            z = _fetch(kc, c, m, index, contiguous, mem, regs, pre, post, ext, ext_row, bufs[2])
            for k in range(m):
                out[k] = y[k] if x[k] < y[k] else (z[k] if x[k] > z[k] else x[k])
        elif (op >= I_ADD and op <= I_OR) or op == I_TIMESTEP:
            y = _fetch(kb, b, m, index, contiguous, mem, regs, pre, post, ext, ext_row, bufs[1])
            _binary(op, out, x, y, m)
        else:
            _unary(op, out, x, m)


@njit(cache=True)
def run_steps(n0, n1, s0, dt, sched, code, mem, regs, arange, gtab, spikes, n_spikes, ptab, ptr, syn_of, delay, pre,
              post, queue, queue_n, queue_now, given_ptr, given_idx, given_store, given_values, ext, ext_bases,
              out_index, out_step, out_group, out_n, reserve):
    """Run steps ``n0..n1-1`` of a run that began at step ``s0``; returns the first step not run
    (< n1 when the spike record is full)."""
    empty = np.zeros(1, dtype=np.int64)
    bufs = np.zeros((3, regs.shape[1]))
    for n in range(n0, n1):
        if out_n[0] + reserve > out_index.size:
            return n
        mem[T_CELL] = n * dt
        mem[STEP_CELL] = float(n)
        for s in range(sched.shape[0]):
            op = sched[s, S_OP]
            g = sched[s, S_GROUP]
            if op == OP_PROGRAM:
                size = gtab[g, G_SIZE]
                row = (n - s0) * size if ext_bases[s] >= 0 else 0
                _program(sched[s, S_START], sched[s, S_STOP], code, size, arange, True, mem, regs, empty, empty, ext,
                         row, bufs)
            elif op == OP_THRESHOLD or op == OP_GIVEN:
                off = gtab[g, G_OFFSET]
                size = gtab[g, G_SIZE]
                count = 0
                if op == OP_THRESHOLD:
                    _program(sched[s, S_START], sched[s, S_STOP], code, size, arange, True, mem, regs, empty,
                             empty, ext, 0, bufs)
                    cond = sched[s, S_COND]
                    for k in range(size):
                        if regs[cond, k] != 0.0:
                            spikes[off + count] = k
                            count += 1
                else:
                    row = n - s0
                    lo = given_ptr[g, row]
                    hi = given_ptr[g, row + 1]
                    for e in range(lo, hi):
                        k = given_idx[e]
                        spikes[off + count] = k
                        count += 1
                        for v in range(given_store.shape[1]):
                            base = given_store[g, v]
                            if base >= 0:
                                mem[base + k] = given_values[v, e]
                n_spikes[g] = count
                ls, nr = sched[s, S_LASTSPIKE], sched[s, S_NOTREF]
                for q in range(count):
                    k = spikes[off + q]
                    if nr >= 0:
                        mem[nr + k] = 0.0
                    if ls >= 0:
                        mem[ls + k] = n * dt
                    if gtab[g, G_RECORD]:
                        out_index[out_n[0]] = k
                        out_step[out_n[0]] = n
                        out_group[out_n[0]] = g
                        out_n[0] += 1
            elif op == OP_RESET:
                off = gtab[g, G_OFFSET]
                _program(sched[s, S_START], sched[s, S_STOP], code, n_spikes[g], spikes[off:], False, mem, regs,
                         empty, empty, ext, 0, bufs)
            else:  # OP_PATHWAY
                p = sched[s, S_PATHWAY]
                src = ptab[p, P_SOURCE]
                nbins = ptab[p, P_NBINS]
                cap = ptab[p, P_CAP]
                qb = ptab[p, P_QBASE]
                qnb = ptab[p, P_QNBASE]
                now = queue_now[p]
                off = gtab[src, G_OFFSET]
                pb = ptab[p, P_PTRBASE]
                for q in range(n_spikes[src]):
                    k = spikes[off + q]
                    for e in range(ptr[pb + k], ptr[pb + k + 1]):
                        syn = syn_of[e]
                        slot = (now + delay[syn]) % nbins
                        queue[qb + slot * cap + queue_n[qnb + slot]] = syn
                        queue_n[qnb + slot] += 1
                m = queue_n[qnb + now]
                if m:
                    start = qb + now * cap
                    if sched[s, S_COND]:  # event by event, all statements per event (Brian2's loop)
                        for e in range(m):
                            _program(sched[s, S_START], sched[s, S_STOP], code, 1, queue[start + e:start + e + 1],
                                     False, mem, regs, pre, post, ext, 0, bufs)
                    else:
                        _program(sched[s, S_START], sched[s, S_STOP], code, m, queue[start:start + m], False, mem,
                                 regs, pre, post, ext, 0, bufs)
                queue_n[qnb + now] = 0
                queue_now[p] = (now + 1) % nbins
    return n1
