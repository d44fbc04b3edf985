"""Read plain Brian2 groups as Loihi compartments, after a change of variables, or say why not.

A :class:`brian2.NeuronGroup` is a Loihi compartment when, with ``v`` the variable its threshold
tests, its equations read (units or none, parameters in the namespace or per neuron)::

    dv/dt = a·v + Σ c_k·I_k + c0 + Σ c_p·p        (a = −1/τ_v ≤ 0, or no equation: no leak)
    dI_k/dt = −I_k/τ_u                            (all currents with one τ_u)
    threshold: v > θ or v >= θ;  reset: v = v_r;  refractory: a duration; (unless refractory)

with ``c0`` a constant drive and ``p`` per-neuron parameters nothing writes (both: the bias). The
change of variables ``v' = v − v_r`` makes the reset 0 (the shifted rest: the leak's target moves
into the bias), the threshold ``θ − v_r``; the bias per step is ``(a·v_r + c0 + Σ c_p·p)·f`` and the
current enters ``u`` as ``c·I·f`` with ``f = τ_v·(1 − e^(−dt/τ_v))`` (``dt`` without leak): exact for
a drive constant over the step. The equations are analysed with Brian2's parser and sympy
(:func:`brian2.parsing.sympytools.str_to_sympy`), not with patterns on the text.

What does not fit this form is returned as *findings* (severity ``"error"``, resource
``"inexpressible"``): the group, the term, why, and the Loihi way to write it where there is one.
"""

import re

import brian2 as b2
import numpy as np
import sympy
from brian2.parsing.sympytools import str_to_sympy

__all__ = ["read_compartment", "read_synaptic_input", "written_variables", "inexpressible"]

_GATE = re.compile(r"\s*\*\s*int\(\s*not_refractory(_post)?\s*\)")


def _parse(code):
    """Brian2's sympy reading of ``code``, with plain symbols (Brian2 marks its symbols real)."""
    expr = str_to_sympy(code)
    return expr.xreplace({sym: sympy.Symbol(str(sym)) for sym in expr.free_symbols})


def inexpressible(group, term, why, loihi_way=""):
    """A finding for something Loihi cannot express (exit code 1)."""
    message = why + (f"; on Loihi: {loihi_way}" if loihi_way else "")
    return {"group": group, "resource": "inexpressible", "value": term, "limit": "Loihi compartment",
            "severity": "error", "message": message}


def _statements(code):
    """(target, operator, expression) of each line ``x = e``, ``x += e``, ``x -= e``, ``x *= e``."""
    out = []
    for line in (code or "").splitlines():
        line = line.split("#")[0].strip()
        if not line:
            continue
        match = re.match(r"^([A-Za-z_][A-Za-z0-9_]*)\s*(\+=|-=|\*=|/=|=)\s*(.+)$", line)
        if match:
            out.append((match.group(1), match.group(2), match.group(3)))
        else:
            out.append((line, "?", ""))
    return out


def written_variables(network_objects):
    """Group name → names of its variables written by synapses, resets or run_regularly code."""
    written = {}
    for obj in network_objects:
        if isinstance(obj, b2.Synapses):
            target = obj.target.source if isinstance(obj.target, b2.Subgroup) else obj.target
            source = obj.source.source if isinstance(obj.source, b2.Subgroup) else obj.source
            for pathway in obj._pathways:
                for name, op, _ in _statements(pathway.code):
                    if name.endswith("_post"):
                        written.setdefault(target.name, set()).add(name[:-5])
                    elif name.endswith("_pre"):
                        written.setdefault(source.name, set()).add(name[:-4])
                    elif name not in obj.variables or name in target.variables and name not in obj.equations.names:
                        written.setdefault(target.name, set()).add(name)
        elif isinstance(obj, b2.PoissonInput):
            written.setdefault(obj.group.name, set()).add(obj._target_var)
    return written


class _Values:
    """Numeric values of identifiers: per-neuron arrays of a group's constant variables, or
    namespace constants resolved as Brian2's ``run()`` would resolve them."""

    def __init__(self, obj, n, namespace, dynamic):
        self.obj, self.n, self.namespace, self.dynamic = obj, n, namespace or {}, set(dynamic)

    def __call__(self, name):
        variables = self.obj.variables
        if name in variables and name not in self.dynamic:
            value = variables[name].get_value()
            return np.asarray(value, dtype=float).copy() if np.ndim(value) else float(value)
        resolved = self.obj.resolve_all([name], run_namespace=self.namespace)[name]
        value = getattr(resolved, "value", resolved)
        return float(np.asarray(value, dtype=float))


def _evaluate(expr, values, n):
    """``expr`` (sympy, free of dynamic variables) per neuron."""
    symbols = sorted(expr.free_symbols, key=str)
    if not symbols:
        return np.full(n, float(expr))
    func = sympy.lambdify(symbols, expr, modules="numpy")
    out = func(*[values(str(s)) for s in symbols])
    return np.broadcast_to(np.asarray(out, dtype=float), (n,)).copy()


def _threshold(group):
    """(variable, sympy rhs, inclusive) of a ``v > θ`` threshold, else None."""
    code = group.events.get("spike")
    if not code:
        return None
    try:
        expr = _parse(code)
    except Exception:
        return None
    if isinstance(expr, (sympy.StrictLessThan, sympy.LessThan)):
        expr = expr.reversed
    if not isinstance(expr, (sympy.StrictGreaterThan, sympy.GreaterThan)):
        return None
    lhs = expr.lhs
    if not (lhs.is_Symbol and str(lhs) in group.variables):
        return None
    return str(lhs), expr.rhs, isinstance(expr, sympy.GreaterThan)


def is_compartment_like(group):
    """Whether ``group``'s threshold tests a state variable against a value (``v > θ``)."""
    found = _threshold(group)
    return found is not None and str(found[1].free_symbols & {sympy.Symbol(found[0])}) == "set()"


def read_compartment(group, namespace, written):
    """Loihi parameters of a NeuronGroup, and the findings for what does not map.

    Parameters
    ----------
    group : brian2.NeuronGroup
    namespace : dict or None
        Run namespace (identifiers not in the group's own namespace).
    written : set of str
        The group's variables that synapses, resets or code write.

    Returns
    -------
    dict or None, list of dict
        ``voltage``, ``current``, ``current_coefficient`` (per neuron), ``tau_v_s``, ``tau_u_s``,
        ``bias`` (per neuron and step), ``v_th``, ``v_offset``, ``refractory_steps``, ``notes``;
        and the findings. None when the group is not a compartment at all.
    """
    name = group.name
    n = int(len(group))
    dt = float(group.clock.dt / b2.second)
    findings, notes = [], []
    found = _threshold(group)
    if found is None:
        findings.append(inexpressible(name, f"threshold {group.events.get('spike')!r}",
                                      "the threshold is not a state variable compared with a value (v > θ)",
                                      "a compartment spikes when v > θ; test the voltage only"))
        return None, findings
    v, theta_expr, inclusive = found
    equations = group.user_equations
    odes = {eq.varname: eq for eq in equations.ordered if eq.type == "differential equation"}
    subexpressions = {eq.varname for eq in equations.ordered if eq.type == "subexpression"}
    dynamic = set(odes) | (set(written) & set(group.variables)) | subexpressions | {"t", "lastspike",
                                                                                    "not_refractory"}
    values = _Values(group, n, namespace, dynamic)
    symbol_v = sympy.Symbol(v)
    if v in odes:
        expr = sympy.expand(_parse(odes[v].expr.code))
    else:
        expr = sympy.Integer(0)
    for sub in subexpressions & {str(s) for s in expr.free_symbols}:
        expr = sympy.expand(expr.subs(sympy.Symbol(sub), _parse(equations[sub].expr.code)))
    dyn_symbols = {sympy.Symbol(d) for d in dynamic if d in group.variables or d in subexpressions}
    a = 0
    c0 = sympy.Integer(0)
    currents = {}
    for term in sympy.Add.make_args(expr):
        in_term = term.free_symbols & dyn_symbols
        text = str(term)
        if not in_term:
            c0 = c0 + term
            continue
        try:
            poly = sympy.Poly(term, *sorted(in_term, key=str))
        except sympy.PolynomialError:
            findings.append(inexpressible(name, text, "a non-linear function of the state (e.g. an exponential "
                                          "term)", "a compartment is linear: leak, current, bias"))
            continue
        if poly.total_degree() != 1 or len(in_term) != 1:
            if symbol_v in in_term and len(in_term) > 1:
                findings.append(inexpressible(
                    name, text, "a conductance: the input is multiplied by the voltage",
                    "current-based synapses (the weight times the driving force at rest)"))
            else:
                findings.append(inexpressible(name, text, "not linear in one state variable",
                                              "a compartment is linear: leak, current, bias"))
            continue
        (variable,) = in_term
        coefficient = term / variable
        if coefficient.free_symbols & dyn_symbols:
            findings.append(inexpressible(name, text, "a coefficient that changes during the run", ""))
            continue
        if variable == symbol_v:
            a = a + coefficient
        elif str(variable) in odes:
            currents[str(variable)] = currents.get(str(variable), 0) + coefficient
        elif str(variable) == "t":
            findings.append(inexpressible(name, text, "an explicit time dependence", "a host input"))
        else:
            findings.append(inexpressible(
                name, text, f"{variable} is written during the run (by synapses or code) and enters dv/dt directly",
                "synapses that add to v or to a decaying current"))
    a_values = _evaluate(sympy.sympify(a), values, n) if a != 0 else np.zeros(n)
    if np.any(a_values > 0):
        findings.append(inexpressible(name, f"{a}*{v}", "the voltage grows by itself (dv/dt = +v/τ)",
                                      "a leak (dv/dt = −v/τ) or none"))
    with np.errstate(divide="ignore"):
        tau_v = np.where(a_values < 0, -1.0 / np.where(a_values < 0, a_values, -1.0), np.inf)
    tau_u = None
    current = ""
    current_coefficient = None
    taus = {}
    for cur, coefficient in currents.items():
        cexpr = sympy.expand(_parse(odes[cur].expr.code))
        k = sympy.diff(cexpr, sympy.Symbol(cur))
        rest = sympy.simplify(cexpr - k * sympy.Symbol(cur))
        if rest != 0 or (k.free_symbols & dyn_symbols):
            findings.append(inexpressible(name, f"d{cur}/dt = {odes[cur].expr.code}",
                                          "a current that is not a plain exponential decay (dI/dt = −I/τ)", ""))
            continue
        k_values = _evaluate(k, values, n)
        if np.any(k_values > 0):
            findings.append(inexpressible(name, f"d{cur}/dt", "a current that grows by itself", ""))
            continue
        taus[cur] = np.where(k_values < 0, -1.0 / np.where(k_values < 0, k_values, -1.0), np.inf)
    distinct = {}
    for cur, tau in taus.items():
        distinct.setdefault(tuple(np.round(tau, 15)), []).append(cur)
    if len(distinct) > 1:
        described = ", ".join(f"{'/'.join(c)}: τ = {np.unique(taus[c[0]])[0] * 1e3:g} ms" for c in distinct.values())
        findings.append(inexpressible(
            name, " + ".join(sorted(taus)), f"two currents with different time constants in one compartment ({described})",
            "a second compartment for the other current, joined to this one by a dendritic join (ADD), "
            "or one time constant for both"))
    elif taus:
        current = sorted(taus)[0]
        tau_u = taus[current]
        notes.append(f"currents {', '.join(sorted(taus))} read as Loihi's u (τ_u = {np.unique(tau_u)[0] * 1e3:g} ms)")
    factor = np.where(np.isfinite(tau_v), tau_v * (1.0 - np.exp(-dt / np.where(np.isfinite(tau_v), tau_v, 1.0))), dt)
    if taus:
        current_coefficient = {cur: _evaluate(sympy.sympify(coefficient), values, n) * factor
                               for cur, coefficient in currents.items() if cur in taus}
    # reset: v = v_r (shifted rest), nothing else
    v_reset = np.zeros(n)
    reset_code = group.event_codes.get("spike")
    if not reset_code:
        findings.append(inexpressible(name, "no reset", "Loihi resets v at every spike", "reset v to a constant"))
    else:
        for target, op, rhs in _statements(reset_code):
            if target == v and op == "=":
                rhs_expr = _parse(rhs)
                if rhs_expr.free_symbols & dyn_symbols:
                    findings.append(inexpressible(name, f"{v} = {rhs}", "a reset that depends on the state "
                                                  "(e.g. subtractive)", "Loihi 1 resets v to 0 (after the shift, to v_r)"))
                else:
                    v_reset = _evaluate(rhs_expr, values, n)
            else:
                findings.append(inexpressible(name, f"{target} {op} {rhs}".strip(),
                                              "a reset that changes more than the voltage (adaptation?)"
                                              if target != v else "a reset that depends on the state",
                                              "a second compartment or a trace for the adaptation"))
    if np.any(v_reset != 0):
        notes.append(f"v read as {v} − v_r (v_r = {np.unique(v_reset)[0]:g}): the shifted rest, reset to 0")
    theta = _evaluate(theta_expr, values, n) - v_reset
    if inclusive:
        notes.append("threshold v >= θ read as v > θ (Loihi's test is strict)")
    bias = (a_values * v_reset + _evaluate(c0, values, n) if c0 != 0 else a_values * v_reset) * factor
    refractory = group._refractory
    steps = 1
    if isinstance(refractory, str):
        findings.append(inexpressible(name, f"refractory={refractory!r}", "a refractory condition, not a duration",
                                      "a refractory period of 1..63 steps"))
    elif refractory is not False and refractory is not None:
        steps = max(1, int(round(float(np.max(np.asarray(refractory))) / dt)))
        flagged = "unless refractory" in (equations[v].flags if v in equations else [])
        if steps > 1 and v in odes and not flagged:
            notes.append(f"{v} integrates while refractory in Brian2 (no '(unless refractory)'); Loihi holds it at 0")
    for obj in group.contained_objects:
        if "run_regularly" in obj.name:
            findings.append(inexpressible(name, obj.name, "a run_regularly: code run every step, outside the "
                                          "compartment's arithmetic", "host code (a snip), or synapses and a bias"))
    return {"voltage": v, "current": current, "current_coefficient": current_coefficient,
            "tau_v_s": None if np.all(np.isinf(tau_v)) else tau_v,
            "tau_u_s": tau_u, "bias": bias if np.any(bias != 0) else None, "v_th": theta,
            "v_offset": v_reset, "refractory_steps": steps, "notes": notes}, findings


def read_synaptic_input(syn, compartment, namespace, source_dynamic, target_dynamic):
    """The weight each synapse adds to the target compartment's v (in v units), or findings.

    Returns
    -------
    dict or None, list of dict
        ``target_variable``, ``w`` (per synapse, v units), ``weight_variable``, ``weight_factor``,
        ``extra`` (further additions: payloads), ``other`` (other statements).
    """
    findings = []
    code = "\n".join(p.code for p in syn._pathways if p.prepost == "pre")
    inputs = {compartment["voltage"]} | set((compartment.get("current_coefficient") or {}).keys())
    target_var, main, extra, other = None, None, [], []
    for name, op, rhs in _statements(code):
        base = name[:-5] if name.endswith("_post") else name
        if base in inputs and op in ("+=", "-=") and (name.endswith("_post") or name not in syn.equations.names):
            rhs = _GATE.sub("", rhs)
            expression = rhs if op == "+=" else f"-({rhs})"
            if target_var is None:
                target_var, main = base, expression
            elif base == target_var:
                extra.append(expression)
            else:
                findings.append(inexpressible(syn.name, f"{name} {op} {rhs}",
                                              "one spike adds to two different variables of the target",
                                              "two synapses objects, one per variable"))
        else:
            other.append((name, op, rhs))
    if target_var is None:
        return None, findings
    for expression in [main] + extra:
        reads = sorted(name for name in map(str, _parse(expression).free_symbols)
                       if _reads_target_state(name, syn, target_dynamic))
        if reads:
            findings.append(inexpressible(syn.name, expression, f"the addition reads {', '.join(reads)}, the target's "
                                          "own state: a synapse adds a stored weight, it cannot read the compartment",
                                          "a constant weight per synapse"))
    if findings:
        return None, findings
    n_syn = len(syn)
    i = np.asarray(syn.variables["_synaptic_pre"].get_value(), dtype=np.int64)
    j = np.asarray(syn.variables["_synaptic_post"].get_value(), dtype=np.int64)
    expr = _parse(main)
    dynamic_syn = {name for name, op, _ in other if name in syn.equations.names}
    for eq in syn.equations.ordered:
        if eq.type == "differential equation":
            dynamic_syn.add(eq.varname)

    def value(name):
        if name.endswith("_pre") or name.endswith("_post"):
            suffix = "_pre" if name.endswith("_pre") else "_post"
            group = syn.source if suffix == "_pre" else syn.target
            base = group.source if isinstance(group, b2.Subgroup) else group
            var = name[: -len(suffix)]
            if suffix == "_pre" and var in source_dynamic:  # (the target's changing state: refused above)
                raise _Dynamic(name)
            values = np.asarray(base.variables[var].get_value(), dtype=float)
            return values[i if suffix == "_pre" else j] if values.ndim else float(values)
        if name in syn.variables and name not in dynamic_syn and not name.startswith("_"):
            val = syn.variables[name].get_value()
            return np.asarray(val, dtype=float).copy() if np.ndim(val) else float(val)
        if name in syn.variables and name in dynamic_syn:
            return np.asarray(syn.variables[name].get_value(), dtype=float).copy()
        resolved = syn.resolve_all([name], run_namespace=namespace or {})[name]
        return float(np.asarray(getattr(resolved, "value", resolved), dtype=float))

    symbols = sorted(expr.free_symbols, key=str)
    try:
        w = np.broadcast_to(np.asarray(sympy.lambdify(symbols, expr, modules="numpy")(*[value(str(s)) for s in symbols])
                                       if symbols else float(expr), dtype=float), (n_syn,)).copy()
    except _Dynamic as exc:
        findings.append(inexpressible(syn.name, main, f"the weight reads {exc.args[0]}, which changes during the run "
                                      "(a conductance or a graded spike)",
                                      "a constant weight per synapse (binary spikes)"))
        return None, findings
    if target_var == compartment["voltage"]:
        per_synapse = np.ones(n_syn)
    else:
        per_synapse = compartment["current_coefficient"][target_var][j]  # j: index in the whole target group
    weight_variable = str(expr) if expr.is_Symbol and str(expr) in syn.variables else ""
    factor_value = float(per_synapse[0]) if per_synapse.size and np.all(per_synapse == per_synapse[0]) else 1.0
    return {"target_variable": target_var, "w": w * per_synapse, "weight_variable": weight_variable,
            "weight_factor": factor_value, "extra": extra, "other": other}, findings


def _reads_target_state(name, syn, target_dynamic):
    """Whether identifier ``name`` of ``syn``'s ``on_pre`` code is a changing variable of its target
    (``v_post``, or ``v`` where the synapses have no variable of that name)."""
    if name.endswith("_post"):
        return name[:-5] in target_dynamic
    return name in target_dynamic and name not in syn.variables


class _Dynamic(Exception):
    """An identifier of a weight expression that changes during the run (a variable of the source)."""
