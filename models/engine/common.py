"""What the compiled engines share: their errors, the checks of a network they can execute, and the
reading of a pathway's synapses into rows by presynaptic neuron.

The vision engine (:mod:`models.engine.vision_description`) and the controller's
(:mod:`models.engine.controller_description`) read a built :class:`brian2.Network` the same way:
its schedule must be :data:`loihi_constraints.compartment.LOIHI_SCHEDULE`, its groups share one
step, each synaptic pathway runs ``on_pre`` only, without delay, and its synapses become rows of a
CSR table by presynaptic neuron in ascending Brian2 synapse index (the order in which Brian2's
generated code delivers a neuron's spike). What a network holds that an engine cannot execute
exactly is refused with :class:`FastEngineError`, which names the object.

The generic engine (:mod:`models.engine.generic`) runs any network the checker reads as
compartments; :func:`admit` is its admission (what it admits and what it refuses), and its
refusals are :class:`GenericEngineError`, a :class:`FastEngineError`.
"""

from contextlib import contextmanager

import brian2 as b2
import numpy as np

from loihi_constraints.compartment import LOIHI_SCHEDULE
from models.errors import ModelError

__all__ = ["FastEngineError", "GenericEngineError", "MONITORS", "admit", "normalise_code", "timestep",
           "check_schedule", "neuron_groups", "check_pathway", "synapse_arrays", "csr_order", "csr_rows", "concatenate",
           "mark_executed", "numpy_description"]


class FastEngineError(ModelError, ValueError):
    """The network holds something the compiled kernel cannot execute exactly; the message names
    the object, what it holds and what the kernel accepts."""


class GenericEngineError(FastEngineError):
    """A network, or a part of one, that the generic engine does not run.

    The message names the object (group, synapses, operation), the term that blocks it and why,
    e.g. ``compile_network: network network: the checker finds terms a Loihi compartment cannot
    express, which the engine does not run either: neurongroup: 'v -= 1' (a reset that depends on
    the state; ...)``.
    """


def normalise_code(code):
    """The lines of a Brian2 code string, blank lines dropped, runs of white space made one space."""
    return [" ".join(line.split()) for line in str(code).strip().splitlines() if line.strip()]


def timestep(duration_s, dt_s):
    """Brian2's ``_timestep``: the whole steps in a duration (with its 1e-3·dt tolerance)."""
    return int(np.int64((duration_s + 1e-3 * dt_s) / dt_s))


def check_schedule(network, caller):
    """Refuse a network whose schedule is not :data:`loihi_constraints.compartment.LOIHI_SCHEDULE`."""
    schedule = list(network.schedule) if network.schedule is not None else list(b2.prefs.core.network.default_schedule)
    if schedule != list(LOIHI_SCHEDULE):
        raise FastEngineError(f"{caller}: network {network.name} has schedule {schedule}; the kernel executes "
                              f"{LOIHI_SCHEDULE}")


def neuron_groups(network, caller):
    """The network's NeuronGroups sorted by name, and their common step (s).

    Raises
    ------
    FastEngineError
        Without a group, or when two groups have different steps.
    """
    groups = sorted((obj for obj in network.objects if isinstance(obj, b2.NeuronGroup)), key=lambda g: g.name)
    if not groups:
        raise FastEngineError(f"{caller}: network {network.name} has no NeuronGroup")
    dt_s = float(groups[0].clock.dt_)
    for group in groups:
        if float(group.clock.dt_) != dt_s:
            raise FastEngineError(f"{caller}: group {group.name} has dt {group.clock.dt}; all groups need the same "
                                  f"step ({dt_s} s)")
    return groups, dt_s


def check_pathway(syn, dt_s, caller):
    """Refuse synapses with pathways other than ``on_pre``, another step or a delay."""
    if len(syn._pathways) != 1 or syn._pathways[0] is not syn.pre:
        raise FastEngineError(f"{caller}: synapses {syn.name} have pathways other than on_pre")
    if float(syn.clock.dt_) != dt_s:
        raise FastEngineError(f"{caller}: synapses {syn.name} have dt {syn.clock.dt}; need {dt_s} s")
    delays = np.asarray(syn.pre.variables["delay"].get_value()) if "delay" in syn.pre.variables else np.zeros(1)
    if np.any(delays != 0):
        raise FastEngineError(f"{caller}: synapses {syn.name} have delays up to {delays.max()} s; the kernel executes "
                              "only the one-step transmission (delay 0)")


def synapse_arrays(syn):
    """``(pre, post, w)`` of every synapse in Brian2's synapse order (int64, int64, float64); pre and
    post index the underlying groups (also when a subgroup was connected)."""
    return (np.asarray(syn.variables["_synaptic_pre"].get_value(), dtype=np.int64),
            np.asarray(syn.variables["_synaptic_post"].get_value(), dtype=np.int64),
            np.asarray(syn.variables["w"].get_value(), dtype=np.float64))


def csr_order(pre, n_rows, offset=0):
    """The CSR layout of synapses by presynaptic row: ``(by_pre, indptr)``.

    ``by_pre`` (int64) orders the synapses by ``pre`` (int64 rows in ``[0, n_rows)``), keeping their
    given order within a row (a stable sort); ``indptr`` (int64, ``n_rows + 1``) are the row pointers,
    starting at ``offset``.
    """
    by_pre = np.argsort(pre, kind="stable")  # the given (synapse) order within each row
    counts = np.bincount(pre, minlength=int(n_rows))
    return by_pre, int(offset) + np.concatenate(([0], np.cumsum(counts))).astype(np.int64)


def csr_rows(syn, n_rows, row_offset, post_offset, synapse_offset):
    """A pathway's synapses as CSR rows by presynaptic neuron, in ascending Brian2 synapse index.

    Parameters
    ----------
    syn : brian2.Synapses
    n_rows : int
        Rows of the table (at least the presynaptic group's size).
    row_offset : int
        Row of the presynaptic neuron 0 (``_synaptic_pre`` indexes the underlying group).
    post_offset : int
        Added to every target index (its group's start in the engine's index space).
    synapse_offset : int
        Position of this pathway's first synapse in the engine's concatenated arrays.

    Returns
    -------
    indptr, post, weight, position : numpy.ndarray
        Row pointers (``n_rows + 1``, from ``synapse_offset``), targets, weights, and the position in
        the concatenated arrays of each Brian2 synapse index (int64, float64).
    """
    pre, post, weight = synapse_arrays(syn)
    by_pre, indptr = csr_order(pre + int(row_offset), n_rows, synapse_offset)
    position = np.empty(len(pre), dtype=np.int64)
    position[by_pre] = int(synapse_offset) + np.arange(len(pre))
    return indptr, post[by_pre] + int(post_offset), weight[by_pre], position


def concatenate(parts, dtype):
    """The parts end to end as one C-contiguous array of ``dtype`` (empty without parts)."""
    return np.ascontiguousarray(np.concatenate(parts).astype(dtype)) if parts else np.zeros(0, dtype=dtype)


def mark_executed(network):
    """Tell Brian2 that the description's objects are executed elsewhere, so that it does not warn,
    when they are deleted, that they were never in a run network."""
    for obj in network.objects:
        for part in [obj, *getattr(obj, "contained_objects", [])]:
            if getattr(part, "_network", "unset") is None:
                part._network = network.id


@contextmanager
def numpy_description():
    """Build a Brian2 description on the NumPy target within the block (the target restored after).

    A description the compiled kernel executes is never run by Brian2, but setting its variables
    (``fire_index``, the weights) makes code objects on the current target: on Cython that is a
    compile of minutes on a cold cache; on NumPy nothing is compiled. The values are the same.
    """
    from models.brian_setup import CACHE_DIR, configure_brian

    if str(b2.prefs.codegen.runtime.cython.cache_dir) != str(CACHE_DIR / "cython"):
        configure_brian()  # now, so that a builder's own call of it does not reset the target inside
    previous = b2.prefs.codegen.target
    b2.prefs.codegen.target = "numpy"
    try:
        yield
    finally:
        b2.prefs.codegen.target = previous


# --- the generic engine's admission --------------------------------------------------------------

#: Objects that only record; the engine records every group's spikes instead.
MONITORS = (b2.SpikeMonitor, b2.StateMonitor, b2.PopulationRateMonitor, b2.EventMonitor)


def admit(network, namespace=None, host_groups=()):
    """The checker's description of ``network`` and its one time step, or :class:`GenericEngineError`
    naming what blocks it: the generic engine's admission.

    A network is admitted when the Loihi checker's reader
    (:func:`loihi_constraints.describe.describe_network`) finds nothing inexpressible in it (every
    group a compartment: leak, current, bias, threshold, reset, refractory period; every synapse an
    addition to the voltage or the current), and when every object is one the engine executes:
    groups and their state updaters, thresholds and resets; synaptic ``on_pre`` pathways with
    their delays (static, or plastic through ``on_pre`` statements alone, as the controller's
    third-factor rule); PoissonInput; SpikeGeneratorGroup, PoissonGroup and host input groups
    (their spikes are inputs); monitors (the engine records every group's spikes itself); a
    :func:`loihi_constraints.compartment.lif_group`'s own current decay; all on one time step.
    Everything else is refused by name: the checker's inexpressible terms (a conductance, an
    exponential term, a subtractive reset, two current time constants, a run_regularly),
    ``on_post`` pathways and synaptic traces (STDP), summed variables, custom events, network
    operations, objects on other clocks.

    Parameters
    ----------
    network : brian2.Network
    namespace : dict, optional
        The run namespace (where the equations' identifiers resolve).
    host_groups : iterable of str
        Groups whose spikes the host sets (through network operations); their spikes are
        inputs of the engine's run, and the network operations are left to the host.

    Returns
    -------
    description : loihi_constraints.describe.NetworkDescription
    dt_s : float
        The step (s) of every object but the monitors and the network operations.
    """
    from loihi_constraints.describe import describe_network

    try:
        description = describe_network(network, label=network.name, namespace=namespace)
    except Exception as exc:  # the checker's own refusal (no compartments, a group outside the network)
        raise GenericEngineError(f"compile_network: network {network.name}: the checker cannot read it ({exc})") \
            from exc
    refused = [f for f in description.findings if f.get("resource") == "inexpressible"]
    if refused:
        listed = "; ".join(f"{f['group']}: {f['value']!r} ({f['message']})" for f in refused)
        raise GenericEngineError(f"compile_network: network {network.name}: the checker finds terms a Loihi "
                                 f"compartment cannot express, which the engine does not run either: {listed}")
    objects = {obj.name: obj for obj in network.objects}
    refused = []
    for syn in description.synapses:
        obj = objects.get(syn.name)
        traces = [eq.varname for eq in obj.equations.ordered if eq.type == "differential equation"] + (
            [eq.varname for eq in obj.event_driven.ordered] if getattr(obj, "event_driven", None) else []) \
            if obj is not None else []
        if syn.on_post.strip() or (syn.plastic and traces):
            refused.append((syn, traces))
    if refused:
        listed = "; ".join(
            f"{syn.name}: " + "; ".join(line.strip() for line in (syn.on_pre + "\n" + syn.on_post).splitlines()
                                        if line.strip())
            + (f" (traces {', '.join(traces)})" if traces else "")
            for syn, traces in refused)
        raise GenericEngineError(f"compile_network: synapses with a postsynaptic pathway or synaptic traces "
                                 f"({listed}); the engine runs on_pre statements only (static synapses, and "
                                 "plasticity written in on_pre alone)")
    hosts = set(host_groups)
    for entry in description.ignored:
        name = entry.split(" ")[0]
        if "NetworkOperation" in entry and hosts:
            continue  # the host's own code: the host groups' spikes are given instead
        if "host code" in entry and "of input" in entry:
            continue  # the code of an input group whose spikes are given
        raise GenericEngineError(f"compile_network: {name}: {entry[len(name):].strip(' ()')}; the engine runs "
                                 "no host code or objects outside the checker's reading"
                                 + (" (name the groups it drives in host_groups to give their spikes instead)"
                                    if "NetworkOperation" in entry else ""))
    for obj in network.objects:
        if isinstance(obj, b2.Synapses):
            for name in getattr(obj, "_summed_updaters", {}) or {}:
                raise GenericEngineError(f"compile_network: synapses {obj.name}: summed variable {name}; the engine "
                                         "runs no summed variables")
        if isinstance(obj, b2.NeuronGroup) and set(obj.events) - {"spike"}:
            raise GenericEngineError(f"compile_network: group {obj.name}: custom events "
                                     f"{sorted(set(obj.events) - {'spike'})}; the engine runs spikes only")
    clocks = {obj.clock.dt_ for obj in network.objects if not isinstance(obj, MONITORS + (b2.NetworkOperation,))}
    if len(clocks) != 1:
        raise GenericEngineError(f"compile_network: network {network.name}: objects with time steps "
                                 f"{sorted(clocks)} s; the engine runs one time step")
    return description, float(clocks.pop())
