"""The DAVIS240C event camera on the drone, looking at the half-black, half-white disk.

The camera looks along the roll axis at the disk, so it sees the horizon at the angle
``disk angle − drone roll angle`` (:mod:`plant.camera.scene` draws the image). Each pixel is a DVS pixel as
the public simulators ESIM and v2e model it:

* it responds to the **log intensity** of its light;
* it fires an ON (OFF) event each time the log intensity has risen (fallen) by its **contrast
  threshold** ``C_on`` (``C_off``) from its memorised reference, and the event moves the reference by
  that threshold; the thresholds are fixed per pixel at construction (**mismatch**, from the seed);
* after an event the pixel is blind for a **refractory period**; by default (``refractory_rule
  = "drop"``, ESIM's rule and the pixel circuit's, whose differencing stage is held in reset) a
  crossing that falls in it emits nothing but still moves the reference, so the change it spans
  is lost; with ``"defer"`` (v2e's rule) the reference moves only with emitted events and the
  crossing fires at the period's end if the log intensity is still beyond the threshold;
* **leak** events (ON) and **shot noise** events (ON or OFF, equally likely) arrive at every pixel as
  Poisson processes at configured rates; they do not move the reference nor start a refractory
  period (v2e resets the reference on a shot-noise event; at 0.001 Hz a pixel that matters for the
  horizon sees one about every 17 minutes, so the difference is not measurable here);
* all events leave the chip through one **read-out bus** of limited rate: first come first served,
  an event that finds the bus busy waits (delayed, never dropped); events of the same 1 µs tick
  are served in a fixed order (noise first, then the pixels in the camera's internal order), as
  an arbiter would. Below the limit this moves events by fractions of a µs; a sensor driven
  beyond it (e.g. 1280×720 at 1200 °/s, about 60 M events/s) queues without bound.

* **hot pixels** (off by default): a fraction of the pixels, drawn from the seed, fire ON events
  at a high Poisson rate of their own.

Not modelled: the photoreceptor's low-pass filter (v2e's intensity-dependent cut-off), the
≈3 µs pixel latency, lens blur and vignetting. At 1200 °/s with the defaults the edge
crosses a pixel 100 px from the centre in 0.5 ms: the pixel fires once or twice (the refractory
period swallows the rest of its ln 8 / 0.2 ≈ 10 crossings), about 0.45 M events/s over the sensor;
with ``"defer"`` all ~10 events follow the edge within about 5 ms (6°), about 2.8 M events/s.

Event times are exact, not sampled: between the trajectory samples given to
:meth:`EventCamera.events_until` the horizon angle is linear in time, each pixel's intensity is a
closed-form function of it, and each threshold crossing is solved in closed form (ESIM interpolates
the log intensity linearly between frames; here no interpolation is needed). Several crossings of
a pixel within one interval each get their own time. The event's integer timestamp is the
microsecond tick in which it happens (``floor`` of the exact time, after the read-out bus).

Cost grows with the number of events, not with pixels × steps: only the pixels the horizon sweeps
(found by binary search among pixels sorted by angle, in bands of radius) and the pixels with a
deferred event due are visited, and each in one pass over a call's segments; a pixel whose
intensity provably stays between its two thresholds while the horizon moves as it does in the
call (its *safe interval*) is not visited at all. So a call costs little when the horizon barely
moves relative to the camera, as in the closed loop (1 ms calls of 21 samples, the drone following
the disk). The loops are compiled with Numba (the first run compiles them for about 30 s and
caches them). Where the horizon moves far between samples (1 ms samples
at 300 °/s and more) the plain segment-by-segment pass is the cheaper one and is used instead;
both give the same events, in the same order.

Determinism: the thresholds come from the seed; the noise is drawn per fixed time block of
:data:`plant.camera.sensor.NOISE_BLOCK_US` from its own ``SeedSequence((seed, stream, block))``; the deterministic part
is exact per sample segment. Chunked and one-shot generation with the same seed and the same
trajectory samples therefore give the same events.

The package
-----------
======================  ===========================================================================
``parameters``          :class:`CameraParameters`: every value of the sensor model, with its source
``scene``               the disk as the camera sees it (:class:`plant.camera.scene.DiskScene`)
``sensor``              :class:`EventCamera`: the pixels' state, the noise, which kernel runs
``recording``           the spinning disk recorded (:func:`record_spinning_disk`); the command line
``pixel``               the per-pixel arithmetic, written once, inlined into every kernel
``bands``               the pixels in bands of radius: which ones a segment of the horizon sweeps
``kernel_segments``     the coaxial rig's segment-by-segment kernel (the reference)
``kernel_one_pass``     the coaxial rig's one-pass kernel (the same events, for slow horizons)
``kernel_line``         the kernel of a general line (a misaligned rig, a shaking camera)
``step``                one call on the coaxial rig in one dispatch: which kernel, then the read-out
``trajectory``          a call's samples checked and cut into segments
``ordering``            the events' order: by µs tick, ties in a fixed order
``readout``             the noise events and the read-out bus
======================  ===========================================================================

Command line::

    python -m plant.camera --speed DEG_PER_S --duration S --out FILE [--seed N] [--plot PNG]
"""

# The public names, re-exported (documented where they are defined: no __all__, so that the API
# reference does not document them twice).
from plant.camera.parameters import REFRACTORY_RULES, CameraParameters
from plant.camera.recording import (PLOT_FRAME_US, RECORD_CHUNK_US, RECORD_SAMPLE_US, main, plot_recording,
                                    record_spinning_disk, spinning_disk_angle_deg, spinning_disk_chunks)
from plant.camera.sensor import MAX_SEGMENT_DEG, NOISE_BLOCK_US, EventCamera
