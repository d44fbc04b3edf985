"""Networks written the way Brian2's documentation writes them, for the Loihi checker's tests.

Each function builds one network with plain Brian2 (no project builders) and returns a Network,
a ``collect()`` list or nothing (the CLI then collects what the function created). Identifiers
resolve in each function's local variables, as ``run()`` at its end would resolve them.
Use: ``python -m loihi_constraints report brian2_networks:cuba`` (with ``tests`` on the path).
"""

import numpy as np
from brian2 import (Hz, Network, NeuronGroup, PoissonGroup, PoissonInput, SpikeGeneratorGroup, SpikeMonitor,
                    Synapses, collect, ms, mV)


def poisson_leaky():
    """A PoissonGroup onto plain leaky neurons, ``dv/dt = -v/(20*ms) : 1``, ``on_pre="v_post += w"``."""
    inputs = PoissonGroup(100, rates=20 * Hz)
    neurons = NeuronGroup(10, "dv/dt = -v/(20*ms) : 1", threshold="v > 1", reset="v = 0", method="exact")
    synapses = Synapses(inputs, neurons, "w : 1", on_pre="v_post += w")
    synapses.connect()
    synapses.w = "0.05 + 0.01 * (i % 4)"
    return Network(inputs, neurons, synapses, SpikeMonitor(neurons))


def cuba():
    """Brian2's classic current-based network (Vogels & Abbott 2005, as in Brian2's examples)."""
    taum, taue, taui = 20 * ms, 5 * ms, 10 * ms
    Vt, Vr, El = -50 * mV, -60 * mV, -49 * mV
    eqs = """
    dv/dt  = (ge+gi-(v-El))/taum : volt (unless refractory)
    dge/dt = -ge/taue : volt
    dgi/dt = -gi/taui : volt
    """
    P = NeuronGroup(4000, eqs, threshold="v>Vt", reset="v = Vr", refractory=5 * ms, method="exact")
    P.v = "Vr + rand() * (Vt - Vr)"
    we = (60 * 0.27 / 10) * mV
    wi = (-20 * 4.5 / 10) * mV
    Ce = Synapses(P, P, on_pre="ge += we")
    Ci = Synapses(P, P, on_pre="gi += wi")
    Ce.connect("i<3200", p=0.02)
    Ci.connect("i>=3200", p=0.02)
    return Network(collect())


def cuba_one_current():
    """CUBA with one synaptic time constant for both signs: a Loihi compartment with δu < 4096."""
    taum, taus = 20 * ms, 5 * ms
    Vt, Vr, El = -50 * mV, -60 * mV, -49 * mV
    eqs = """
    dv/dt = (g-(v-El))/taum : volt (unless refractory)
    dg/dt = -g/taus : volt
    """
    P = NeuronGroup(4000, eqs, threshold="v>Vt", reset="v = Vr", refractory=5 * ms, method="exact")
    Ce = Synapses(P, P, on_pre="g += 1.62*mV")
    Ci = Synapses(P, P, on_pre="g -= 9*mV")
    Ce.connect("i<3200", p=0.02)
    Ci.connect("i>=3200", p=0.02)
    return Network(collect())


def many_leaky(n=140 * 1024):
    """About 140 cores' worth of plain leaky neurons, each driven by its own input."""
    source = SpikeGeneratorGroup(n, np.arange(0, n, 97), np.arange(0, n, 97) % 50 * ms)
    neurons = NeuronGroup(n, "dv/dt = -v/(10*ms) : 1", threshold="v > 0.5", reset="v = 0", method="exact")
    feed = Synapses(source, neurons, on_pre="v += 1")
    feed.connect(j="i")
    return Network(source, neurons, feed)


def stdp():
    """Pair-based STDP (Song, Miller & Abbott 2000), as in Brian2's documentation."""
    N, taum, taupre, taupost = 1000, 10 * ms, 20 * ms, 20 * ms
    Ee, vt, vr, El, taue = 0 * mV, -54 * mV, -60 * mV, -74 * mV, 5 * ms
    gmax, dApre = 0.01, 0.01
    dApost = -dApre * taupre / taupost * 1.05
    dApost *= gmax
    dApre *= gmax
    eqs_neurons = """
    dv/dt = (ge + (El - v)) / taum : volt
    dge/dt = -ge / taue : volt
    """
    poisson_input = PoissonGroup(N, rates=15 * Hz)
    neurons = NeuronGroup(1, eqs_neurons, threshold="v>vt", reset="v = vr", method="exact")
    S = Synapses(poisson_input, neurons,
                 """w : 1
                    dapre/dt = -apre / taupre : 1 (event-driven)
                    dapost/dt = -apost / taupost : 1 (event-driven)""",
                 on_pre="""ge += w * mV
                    apre += dApre
                    w = clip(w + apost, 0, gmax)""",
                 on_post="""apost += dApost
                     w = clip(w + apre, 0, gmax)""")
    S.connect()
    S.w = "rand() * gmax"
    return Network(collect())


def coba():
    """Conductance-based synapses: the input is multiplied by the driving force (Ee - v)."""
    taum, taue, Ee, El = 20 * ms, 5 * ms, 0 * mV, -60 * mV
    eqs = """
    dv/dt = (ge * (Ee - v) + El - v) / taum : volt
    dge/dt = -ge / taue : 1
    """
    inputs = PoissonGroup(50, rates=10 * Hz)
    neurons = NeuronGroup(20, eqs, threshold="v > -50*mV", reset="v = -60*mV", method="euler")
    syn = Synapses(inputs, neurons, on_pre="ge += 0.1")
    syn.connect(p=0.5)
    return Network(collect())


def exponential_if():
    """An exponential integrate-and-fire neuron: a term exp((v - VT)/DeltaT)."""
    taum, El, VT, DeltaT = 20 * ms, -70 * mV, -50 * mV, 2 * mV
    neurons = NeuronGroup(10, "dv/dt = (El - v + DeltaT * exp((v - VT) / DeltaT)) / taum : volt",
                          threshold="v > -30*mV", reset="v = El", method="euler")
    inputs = PoissonGroup(10, rates=50 * Hz)
    syn = Synapses(inputs, neurons, on_pre="v_post += 2*mV")
    syn.connect(j="i")
    return Network(collect())


def shifted_rest_with_drive():
    """Leaky neurons with a constant drive per neuron (a rest above threshold for some): bias profiles."""
    tau = 10 * ms
    neurons = NeuronGroup(100, """dv/dt = (v0 - v) / tau : volt (unless refractory)
                                  v0 : volt (constant)""",
                          threshold="v > -50*mV", reset="v = -65*mV", refractory=2 * ms, method="exact")
    neurons.v0 = "-65*mV + 20*mV * i / 99"
    neurons.v = -65 * mV
    return Network(neurons, SpikeMonitor(neurons))


def run_regularly_noise():
    """A group whose voltage a run_regularly operation perturbs every step."""
    inputs = PoissonGroup(20, rates=30 * Hz)
    neurons = NeuronGroup(20, "dv/dt = -v/(15*ms) : 1", threshold="v > 1", reset="v = 0", method="exact")
    neurons.run_regularly("v += 0.01 * randn()", dt=1 * ms)
    syn = Synapses(inputs, neurons, on_pre="v += 0.3")
    syn.connect(j="i")
    return Network(collect())


def subtractive_reset():
    """A reset that subtracts the threshold instead of setting a value."""
    inputs = PoissonGroup(5, rates=100 * Hz)
    neurons = NeuronGroup(5, "dv/dt = -v/(10*ms) : 1", threshold="v > 1", reset="v -= 1", method="exact")
    syn = Synapses(inputs, neurons, on_pre="v += 0.4", delay=2 * ms)
    syn.connect(j="i")
    return Network(collect())


def poisson_input_magic():
    """PoissonInput onto leaky neurons with a current, collected magically (the function returns nothing)."""
    tau, tau_s = 10 * ms, 2 * ms
    neurons = NeuronGroup(50, """dv/dt = (I - v) / tau : 1
                                 dI/dt = -I / tau_s : 1""", threshold="v >= 1", reset="v = 0", method="exact")
    drive = PoissonInput(neurons, "I", N=200, rate=5 * Hz, weight=0.2)
    monitor = SpikeMonitor(neurons)
    print(f"{len(neurons)} neurons, {drive.N} Poisson sources each, recorded by {monitor.name}")


def voltage_dependent_synapse(after_a_weight=True):
    """A synapse whose addition scales with the target's voltage, ``v_post += 0.5*v_post``: the
    second, after ``v_post += w``, or with ``after_a_weight=False`` the only one."""
    inputs = PoissonGroup(5, rates=100 * Hz)
    neurons = NeuronGroup(5, "dv/dt = -v/(10*ms) : 1", threshold="v > 1", reset="v = 0", method="exact")
    on_pre = "v_post += w\nv_post += 0.5*v_post" if after_a_weight else "v_post += 0.5*v_post"
    syn = Synapses(inputs, neurons, "w : 1", on_pre=on_pre)
    syn.connect(j="i")
    syn.w = 0.3
    return Network(collect())


def presynaptic_voltage_weight():
    """A synapse that adds the source neuron's voltage, a graded spike: ``v_post += 0.2*v_pre``."""
    inputs = PoissonGroup(5, rates=100 * Hz)
    first = NeuronGroup(5, "dv/dt = -v/(10*ms) : 1", threshold="v > 1", reset="v = 0", method="exact")
    second = NeuronGroup(5, "dv/dt = -v/(10*ms) : 1", threshold="v > 1", reset="v = 0", method="exact")
    drive = Synapses(inputs, first, on_pre="v_post += 0.6")
    drive.connect(j="i")
    graded = Synapses(first, second, on_pre="v_post += 0.2*v_pre")
    graded.connect(j="i")
    return Network(collect())
