"""One accelerometer sample of the g-switch, in plain scalar arithmetic: what the sampled switch
(:mod:`nrv_sim.gswitch`) senses, and whether a sample leaves an open switch as it was.

The flight kernel compiles these very functions (``nrv_sim.kernel.sampling``): a simulator that
integrates the flight in compiled code takes the *quiet* samples of an open switch itself (the
sensed acceleration below the closing level, no qualifying run in progress: nothing changes but
the count of samples taken) and hands every other sample to the switch, which decides it
(``GSwitch.sampling_plan``, ``GSwitch.took_samples``). The rules are the switch's (module doc of
:mod:`nrv_sim.gswitch`): sensed = ``ax_true + bias_g + noise_sigma_g * z_k``; a run starts at a
sample with ``sensed >= L``; a run ends at a sample below ``L``; the switch closes on a qualifying
sample. Tested against the switch's own vectorised samples. Imports nothing of ours (the kernel's
cache fingerprint covers this file).
"""
from __future__ import annotations

import math


def sensed_g(ax_true_g: float, bias_g: float, sigma_g: float, z: float) -> float:
    """The sensed acceleration of one sample [g]: the true one plus the bias, plus the noise
    ``sigma_g * z`` where the accelerometer is noisy (``z`` its standard normal draw; not read
    where ``sigma_g`` is 0). The same operations, in the same order, as ``GSwitch._samples``."""
    s = ax_true_g + bias_g
    if sigma_g > 0.0:
        s = s + sigma_g * z
    return s


def quiet_sample(ax_true_g: float, bias_g: float, sigma_g: float, z: float, close_level_g: float,
                 in_run: bool) -> bool:
    """Whether a sample of an open switch changes nothing but the count of samples taken: no run
    in progress, a finite acceleration, and the sensed value below the closing level ``L`` (no run
    starts, none ends, the switch does not close, no event)."""
    if in_run or not math.isfinite(ax_true_g):
        return False
    return not (sensed_g(ax_true_g, bias_g, sigma_g, z) >= close_level_g)
