"""The Hough network on its peer simulators, side by side with ours, on the same input spikes.

Input: the camera's events of the disk at 100 and 1200 °/s (:func:`plant.camera.record_spinning_disk`),
down-sampled into the 60 × 45 input cells at 50 µs steps as the network does; each (cell, step)
with at least one event becomes one input spike (the peers take one spike per axon and step, so
every simulator gets exactly these spikes: our networks are fed one event per spiking cell-step).

Network on the peers: input (2,700) → binary Hough synapses (:func:`models.vision.hough_geometry.
hough_connections`) → 3,600 Hough compartments (decay τ = 3 steps, threshold 20 weights, spike when
v > threshold) → 90 read-out compartments (any Hough spike of the θ). Each peer adds the step's
input before testing the threshold, the same order as :data:`loihi_constraints.compartment.LOIHI_SCHEDULE`, so
no threshold correction is needed (the trap of /shared/notes/peer-emulators.md is Brian2's
*default* schedule). Ours: the whole five-layer network, on the compiled kernel and on Brian2's
Cython runtime, same input, same sitting.

Peers (each in its own process; a peer that does not install is a row saying why):

* brian2-loihi 0.5.2 (this venv): integer Loihi arithmetic in Brian2 (δv = 1161, weight mantissa 1
  = 64, threshold mantissa 20 = 1280, dt counted in steps);
* nengo-loihi 1.1.0 emulator (its own venv ``.cache/peers/nengo``, NumPy < 2): ``LoihiBlock`` +
  ``Synapse`` + ``SpikeInput``, discretised (the bit-level emulator), threshold set after
  ``discretize_model`` to 20 quantised weights;
* Lava 0.10.0 CPU back-end (its own venv ``.cache/peers/lava``, Python 3.10, NumPy < 2):
  ``RingBuffer`` source → ``Sparse`` → ``LIF`` (floating point, du = 1, dv = 1 − e^(−1/3)) →
  ``Sparse`` → ``LIF``, spikes counted by a non-decaying ``LIF`` that never fires (a
  ``RingBuffer`` sink of the whole raster takes minutes to read back).

Each row: the peer's real-time factor (wall time of its run / simulated time; the chip itself is
1.0), ours from the same run in the note, and the Hough spike count against ours.
"""

import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

from benchmarks._child import REPO

#: Venvs of the peers that need other versions of NumPy or Python.
PEER_VENVS = {"nengo-loihi": REPO / ".cache" / "peers" / "nengo", "lava": REPO / ".cache" / "peers" / "lava"}
#: How to install each venv (the notes' recipe).
PEER_INSTALL = {
    "nengo-loihi": 'python3 -m venv .cache/peers/nengo && .cache/peers/nengo/bin/pip install nengo-loihi==1.1.0 '
                   'nengo==3.2.0 "numpy<2" "scipy<1.14"',
    "lava": '~/.pyenv/versions/3.10.*/bin/python -m venv .cache/peers/lava && .cache/peers/lava/bin/pip install '
            'lava-nc==0.10.0 "numpy<2"',
}
#: Disk speeds (°/s) of the two inputs [chosen: 1200 °/s in front of the still drone gives about
#: 2 M input spikes/s, the network's worst case; 100 °/s about 0.25 M/s, near the closed loop's
#: rate while the drone tracks the disk].
SPEEDS_DEG_S = (100.0, 1200.0)
#: Steps simulated (50 µs each) [chosen: 4000 steps = 0.2 s, enough for steady rates; the slowest
#: peer takes about a minute]; quick: 1000.
N_STEPS = 4000
DT_US = 50
HOUGH_THRESHOLD = 20
HOUGH_DECAY_STEPS = 3.0


def peer_input(n_steps, speed_deg_s, seed=0):
    """Input spikes of ``n_steps`` steps: (steps, cells) of the unique cell-steps, and the events.

    Returns
    -------
    steps, cells : numpy.ndarray
        One input spike per (cell, step) with at least one event (int64, sorted by step, cell).
    events : numpy.ndarray
        One event per spike, at the step's start time, at the cell's first pixel: fed to our
        networks they give exactly these input spikes with an event count of 1.
    """
    from models.vision import hough_geometry as geometry
    from plant.camera import record_spinning_disk
    from plant.events import make_events

    duration_s = (n_steps - 8) * DT_US * 1e-6  # the last spikes still reach the read-out
    events, _, _ = record_spinning_disk(speed_deg_s, duration_s, seed=seed, spin_up_s=0.0)
    steps = -((-np.asarray(events["t"], dtype=np.int64)) // DT_US)
    cells = geometry.input_cell_of_event(events["x"], events["y"], 240)
    n_columns, _ = geometry.input_shape(240, 180)
    key = np.unique(steps * 1_000_000 + cells)
    steps, cells = key // 1_000_000, key % 1_000_000
    x = (cells % n_columns) * 4
    y = (cells // n_columns) * 4
    return steps, cells, make_events(x, y, steps * DT_US, np.ones_like(steps))


def _ours(events, n_steps):
    """Our five-layer network on the kernel and on Brian2's runtime: RTFs and Hough spike counts."""
    from models.brian_setup import configure_brian
    from models.engine.fast_vision import FastHoughNetwork, brian2_layer_spikes, estimate_angles_fast
    from models.vision.hough_snn import SpikingHoughNetwork, estimate_angles_snn

    configure_brian()
    fast = FastHoughNetwork(monitor_layers=("hough", "readout"))
    estimate_angles_fast(events[:10], 240, 180, network=fast)  # compile
    start = time.perf_counter()
    estimate_angles_fast(events, 240, 180, network=fast)
    fast_wall = time.perf_counter() - start
    brian = SpikingHoughNetwork(monitor_layers=("hough", "readout"))
    estimate_angles_snn(events[:10], 240, 180, network=brian)  # compile / load the code objects
    start = time.perf_counter()
    estimate_angles_snn(events, 240, 180, network=brian)
    brian_wall = time.perf_counter() - start
    steps_run = fast.current_step
    return {"fast_rtf": fast_wall / (steps_run * DT_US * 1e-6), "brian2_rtf": brian_wall / (steps_run * DT_US * 1e-6),
            "hough_spikes": int(len(fast.layer_spikes("hough")[0])),
            "readout_spikes": int(len(fast.layer_spikes("readout")[0])),
            "brian2_hough_spikes": int(len(brian2_layer_spikes(brian, "hough")[0]))}


# Each peer script reads the input file (argv[1]), runs, and prints one JSON line.
_COMMON = """
import json, sys, time
import numpy as np
data = np.load(sys.argv[1])
steps, cells, pre, post = data["steps"], data["cells"], data["pre"], data["post"]
n_steps = int(data["n_steps"]); n_in, n_hough, n_theta, n_r = 2700, 3600, 90, 40
readout_pre = np.arange(n_hough); readout_post = readout_pre // n_r
decay = 1.0 - np.exp(-1.0 / 3.0)
"""

_BRIAN2_LOIHI = _COMMON + """
import warnings; warnings.filterwarnings("ignore")
from models.brian_setup import configure_brian
configure_brian()
import brian2 as b2
from brian2_loihi import (LoihiNetwork, LoihiNeuronGroup, LoihiSpikeGeneratorGroup, LoihiSpikeMonitor,
                          LoihiSynapses, synapse_sign_mode)
t0 = time.perf_counter()
net = LoihiNetwork()
inputs = LoihiSpikeGeneratorGroup(n_in, cells, steps, name="peer_input")
hough = LoihiNeuronGroup(n_hough, refractory=1, threshold_v_mant=20, decay_v=int(round(4096 * decay)), decay_I=4096,
                         name="peer_hough")
readout = LoihiNeuronGroup(n_theta, refractory=1, threshold_v_mant=0, decay_v=4096, decay_I=4096, name="peer_readout")
s1 = LoihiSynapses(inputs, hough, sign_mode=synapse_sign_mode.EXCITATORY, name="peer_s1")
s1.connect(i=pre, j=post); s1.w = 1
s2 = LoihiSynapses(hough, readout, sign_mode=synapse_sign_mode.EXCITATORY, name="peer_s2")
s2.connect(i=readout_pre, j=readout_post); s2.w = 1
m1, m2 = LoihiSpikeMonitor(hough), LoihiSpikeMonitor(readout)
net.add(inputs, hough, readout, s1, s2, m1, m2)
net.run(1)  # compile (cached after the first time); LoihiNetwork.run counts steps
build = time.perf_counter() - t0
start = time.perf_counter()
net.run(n_steps - 1)
wall = time.perf_counter() - start
print(json.dumps({"wall_s": wall, "steps": n_steps - 1, "build_s": build, "hough_spikes": int(m1.num_spikes),
                  "readout_spikes": int(m2.num_spikes), "version": "brian2-loihi 0.5.2, Brian2 " + b2.__version__}))
"""

_NENGO_LOIHI = _COMMON + """
import warnings; warnings.filterwarnings("ignore")
import scipy.sparse
import nengo_loihi
from nengo_loihi.block import Axon, LoihiBlock, Synapse
from nengo_loihi.builder import Model
from nengo_loihi.builder.discretize import discretize_model
from nengo_loihi.emulator import EmulatorInterface
from nengo_loihi.inputs import SpikeInput
from nengo_loihi.probe import LoihiProbe
t0 = time.perf_counter()
model = Model()
spike_input = SpikeInput(n_in)
bounds = np.searchsorted(steps, np.arange(n_steps + 1))
for s in range(n_steps):
    if bounds[s + 1] > bounds[s]:
        spike_input.add_spikes(s + 1, cells[bounds[s]:bounds[s + 1]])
model.add_input(spike_input)
hough = LoihiBlock(n_hough, label="hough")
hough.compartment.configure_lif(tau_rc=3.0, tau_ref=0.0, vth=float(20), dt=1.0)
hough.compartment.configure_filter(0)
hough.compartment.decay_v[:] = decay
model.add_block(hough)
readout = LoihiBlock(n_theta, label="readout")
readout.compartment.configure_relu(vth=0.5, dt=1.0)
readout.compartment.configure_filter(0)
model.add_block(readout)
syn1 = Synapse(n_in, label="s1")
syn1.set_weights(scipy.sparse.csr_matrix((np.ones(len(pre)), (pre, post)), shape=(n_in, n_hough)))
hough.add_synapse(syn1)
axon1 = Axon(n_in); axon1.target = syn1; spike_input.add_axon(axon1)
syn2 = Synapse(n_hough, label="s2")
syn2.set_weights(scipy.sparse.csr_matrix((np.ones(n_hough), (readout_pre, readout_post)), shape=(n_hough, n_theta)))
readout.add_synapse(syn2)
axon2 = Axon(n_hough); axon2.target = syn2; hough.add_axon(axon2)
p1 = LoihiProbe(target=hough, key="spiked"); p2 = LoihiProbe(target=readout, key="spiked")
model.add_probe(p1); model.add_probe(p2)
discretize_model(model)
# after discretize: the threshold must be 20 quantised input weights (its automatic choice is
# derived from vth and the weight scale; the notes warn it can sit above one quantised spike)
w_int = int(np.max(syn1.weights[0]))
scale = 2 ** (6 + int(syn1.synapse_cfg.weight_exp))
hough.compartment.vth[:] = (20 * w_int * scale) // 64
build = time.perf_counter() - t0
emu = EmulatorInterface(model, seed=0)
start = time.perf_counter()
emu.run_steps(n_steps)
wall = time.perf_counter() - start
s1 = np.asarray(emu.collect_probe_output(p1)); s2 = np.asarray(emu.collect_probe_output(p2))
print(json.dumps({"wall_s": wall, "steps": n_steps, "build_s": build, "hough_spikes": int(s1.sum()),
                  "readout_spikes": int(s2.sum()), "version": "nengo-loihi " + nengo_loihi.__version__ + " emulator"}))
"""

_LAVA = _COMMON + """
import scipy.sparse
from lava.magma.core.run_conditions import RunSteps
from lava.magma.core.run_configs import Loihi1SimCfg
from lava.proc.dense.process import Dense
from lava.proc.io.source import RingBuffer as Source
from lava.proc.lif.process import LIF
from lava.proc.sparse.process import Sparse
t0 = time.perf_counter()
data_in = np.zeros((n_in, n_steps))
data_in[cells, steps] = 1.0
source = Source(data=data_in)
w1 = scipy.sparse.csr_matrix((np.ones(len(pre)), (post, pre)), shape=(n_hough, n_in))
s1 = Sparse(weights=w1)
hough = LIF(shape=(n_hough,), du=1.0, dv=decay, vth=20.0, bias_mant=0)
w2 = scipy.sparse.csr_matrix((np.ones(n_hough), (readout_post, readout_pre)), shape=(n_theta, n_hough))
s2 = Sparse(weights=w2)
readout = LIF(shape=(n_theta,), du=1.0, dv=1.0, vth=0.5, bias_mant=0)
# spike counters: a compartment without decay that never fires sums its input (reading whole spike
# rasters out of Lava through a sink costs minutes at these sizes)
count_h = LIF(shape=(1,), du=1.0, dv=0.0, vth=1e15, bias_mant=0)
count_r = LIF(shape=(1,), du=1.0, dv=0.0, vth=1e15, bias_mant=0)
c1, c2 = Dense(weights=np.ones((1, n_hough))), Dense(weights=np.ones((1, n_theta)))
source.s_out.connect(s1.s_in); s1.a_out.connect(hough.a_in); hough.s_out.connect(s2.s_in)
s2.a_out.connect(readout.a_in)
hough.s_out.connect(c1.s_in); c1.a_out.connect(count_h.a_in)
readout.s_out.connect(c2.s_in); c2.a_out.connect(count_r.a_in)
build = time.perf_counter() - t0
start = time.perf_counter()
source.run(condition=RunSteps(num_steps=n_steps), run_cfg=Loihi1SimCfg(select_tag="floating_pt"))
wall = time.perf_counter() - start
n_h, n_r = float(count_h.v.get()[0]), float(count_r.v.get()[0])
source.stop()
print(json.dumps({"wall_s": wall, "steps": n_steps, "build_s": build, "hough_spikes": int(round(n_h)),
                  "readout_spikes": int(round(n_r)), "version": "Lava 0.10.0 CPU floating point, Sparse"}))
"""

_PEERS = {
    "brian2-loihi": (None, _BRIAN2_LOIHI),
    "nengo-loihi": (PEER_VENVS["nengo-loihi"], _NENGO_LOIHI),
    "lava": (PEER_VENVS["lava"], _LAVA),
}


def _run_peer(name, input_path, timeout_s):
    venv, script = _PEERS[name]
    python = sys.executable if venv is None else str(Path(venv) / "bin" / "python")
    if venv is not None and not Path(python).exists():
        return None, f"not installed: no venv at {Path(venv).relative_to(REPO)} (install: {PEER_INSTALL[name]})"
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO)
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as handle:
        handle.write(textwrap.dedent(script))
        script_path = handle.name
    try:
        completed = subprocess.run([python, script_path, str(input_path)], cwd=REPO, env=env, capture_output=True,
                                   text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return None, f"did not finish within {timeout_s} s"
    finally:
        os.unlink(script_path)
    lines = [line for line in completed.stdout.splitlines() if line.startswith("{")]
    if completed.returncode != 0 or not lines:
        text = (completed.stderr or completed.stdout or "no output").strip().splitlines()
        return None, f"failed (exit {completed.returncode}): {text[-1][:160] if text else ''}"
    return json.loads(lines[-1]), ""


def run(quick=False):
    """Measure; returns benchmark rows (see :mod:`benchmarks`)."""
    rows = []
    for speed in SPEEDS_DEG_S:
        rows.extend(_rows_for_speed(speed, 1000 if quick else N_STEPS, quick))
    return rows


def _rows_for_speed(speed, n_steps, quick):
    from models.vision import hough_geometry as geometry

    steps, cells, events = peer_input(n_steps, speed)
    pre, post = geometry.hough_connections(240, 180)
    ours = _ours(events, n_steps)
    rate = f"{len(steps) / (n_steps * DT_US * 1e-6) / 1e3:.0f} k input spikes/s"
    tag = f"{speed:g} deg/s"
    rows = [
        {"name": f"peers @{tag}: ours, compiled kernel, RTF", "value": ours["fast_rtf"], "unit": "s/s",
         "goal": "<= 0.1", "note": f"five-layer network, {n_steps} steps, {rate}; Hough spikes {ours['hough_spikes']}"},
        {"name": f"peers @{tag}: ours, Brian2 Cython runtime, RTF", "value": ours["brian2_rtf"], "unit": "s/s",
         "goal": "reference", "note": f"same network and input; Hough spikes {ours['brian2_hough_spikes']}"},
    ]
    with tempfile.TemporaryDirectory() as folder:
        input_path = Path(folder) / "peer_input.npz"
        np.savez(input_path, steps=steps, cells=cells, pre=pre, post=post, n_steps=n_steps)
        for name in _PEERS:
            figures, why = _run_peer(name, input_path, timeout_s=600 if quick else 1200)
            if figures is None:
                rows.append({"name": f"peers @{tag}: {name}, RTF", "value": None, "unit": "s/s", "goal": "",
                             "note": why})
                continue
            rtf = figures["wall_s"] / (figures["steps"] * DT_US * 1e-6)
            diff = (figures["hough_spikes"] - ours["hough_spikes"]) / max(ours["hough_spikes"], 1)
            rows.append({
                "name": f"peers @{tag}: {name}, RTF", "value": rtf, "unit": "s/s", "goal": "",
                "note": f"{figures['version']}; Hough + read-out, {rate}; ours in this run: kernel "
                        f"{ours['fast_rtf']:.3g}, Brian2 {ours['brian2_rtf']:.3g} ({rtf / ours['fast_rtf']:.0f}x "
                        f"the kernel's); Hough spikes {figures['hough_spikes']} vs ours "
                        f"{ours['hough_spikes']} ({diff:+.1%}); build {figures['build_s']:.1f} s"})
    return rows


if __name__ == "__main__":
    import benchmarks.__main__ as table

    print(table.format_table(run(quick="--quick" in sys.argv)))
