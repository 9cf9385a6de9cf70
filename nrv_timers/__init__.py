"""NRV flight software: the onboard timer logic (pure numpy core; the ROS 2 node lives in
``ros/timer_node``):

- :mod:`nrv_timers.core`: the timer logic (``TimerLogic``), its settings (``TimerSettings``,
  ``SettingsLimits``), its clock (``ClockModel``), its events and their validation.

The g-switch and its accelerometer are simulated hardware, and the offline wiring of switch and
timer is the simulator's: both live in ``nrv_sim`` (``nrv_sim.gswitch``, ``nrv_sim.onboard``).
"""

from .core import (
    COMMAND_KINDS,
    EVENT_KINDS,
    TIME_TOL_S,
    ClockModel,
    SettingsError,
    SettingsLimits,
    TimerEvent,
    TimerLogic,
    TimerSettings,
    TimerState,
    ideal_fire_times,
    tick_ceil,
    validate_clock,
    validate_settings,
)

__all__ = [
    "COMMAND_KINDS",
    "EVENT_KINDS",
    "TIME_TOL_S",
    "ClockModel",
    "SettingsError",
    "SettingsLimits",
    "TimerEvent",
    "TimerLogic",
    "TimerSettings",
    "TimerState",
    "ideal_fire_times",
    "tick_ceil",
    "validate_clock",
    "validate_settings",
]
