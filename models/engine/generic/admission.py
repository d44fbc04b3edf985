"""What the generic engine runs: the checker's reading of a network, and the objects beyond it.

A network is admitted when the Loihi checker's reader (:func:`loihi_constraints.describe.describe_network`)
finds nothing inexpressible in it (every group a compartment: leak, current, bias, threshold,
reset, refractory period; every synapse an addition to the voltage or the current), and when
every object is one the engine executes: groups and their state updaters, thresholds and resets;
synaptic ``on_pre`` pathways with their delays (static, or plastic through ``on_pre`` statements
alone, as the controller's third-factor rule); PoissonInput; SpikeGeneratorGroup, PoissonGroup
and host input groups (their spikes are inputs); monitors (the engine records every group's
spikes itself); a :func:`loihi_constraints.compartment.lif_group`'s own current decay.

Everything else is refused by name (:class:`~models.engine.generic.errors.GenericEngineError`):
the checker's inexpressible terms (a conductance, an exponential term, a subtractive reset, two
current time constants, a run_regularly), ``on_post`` pathways and synaptic traces (STDP), summed
variables, custom events, network operations, objects on other clocks.
"""

import brian2 as b2

from loihi_constraints.describe import describe_network

from .errors import GenericEngineError

__all__ = ["admit", "MONITORS"]

#: Objects that only record; the engine records every group's spikes instead.
MONITORS = (b2.SpikeMonitor, b2.StateMonitor, b2.PopulationRateMonitor, b2.EventMonitor)


def admit(network, namespace=None, host_groups=()):
    """The checker's description of ``network``, or GenericEngineError naming what blocks it.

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
    loihi_constraints.describe.NetworkDescription
    """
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
    return description
