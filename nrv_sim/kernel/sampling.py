"""The g-switch's accelerometer samples, compiled: the sensor model as data.

A lane whose switch is sampled, open and in no qualifying run (``TimerBank.sampling_plan``) stops
at each of its samples (``(k + 1) / rate``, as the switch's next time says) and the kernel takes
the sample itself when it is quiet: :func:`nrv_sim.accelerometer.quiet_sample` of the true A_x there,
the lane's bias, noise sigma and draw, and closing level, the very function the switch's rules are
written in, compiled here. A quiet sample changes nothing but the count of samples taken
(``sint[1]``); the right-hand side it evaluated is the next step's first stage, as after any time
stop. Any other sample (one that starts a run or closes the switch, a non-finite A_x, a draw
beyond the block of draws the switch holds) returns to Python at its time (``R_SAMPLE``), which
hands it to the switch (``TimerBank.on_time``) as every sample was before. Python reports the
samples taken to the bank after the call (``TimerBank.took_samples``).

The functions are inlined into their caller (no cache of their own); the kernel's cache
fingerprint covers nrv_sim/accelerometer.py (:func:`nrv_sim.kernel.sources_fingerprint`).
"""
from __future__ import annotations

from .. import accelerometer as _sensing

from .timing import inline_from

#: :func:`nrv_sim.accelerometer.sensed_g`, compiled
sensed = inline_from(_sensing.sensed_g)
#: :func:`nrv_sim.accelerometer.quiet_sample`, compiled: its call of ``sensed_g`` bound to the
#: compiled :data:`sensed`
quiet_sample = inline_from(_sensing.quiet_sample, sensed_g=sensed)

#: the sensor-model source compiled into the kernel (part of the cache fingerprint)
SOURCES = (_sensing.__file__,)
