"""NRV onboard chain (pure numpy cores; the ROS 2 node lives in ``ros/timer_node``):

- :mod:`nrv_timers.core`: the timer logic, the flight software (``TimerLogic``), and the data
  types every part shares (settings, hardware model, events, validation);
- :mod:`nrv_timers.gswitch`: the g-switch and its accelerometer, hardware (``GSwitch``);
- :mod:`nrv_timers.onboard`: the two wired together in one process (``TimerBank``), what the
  offline simulator flies.
"""

from .core import (
    COMMAND_KINDS,
    EVENT_KINDS,
    TIME_TOL_S,
    HardwareModel,
    SettingsError,
    SettingsLimits,
    TimerEvent,
    TimerLogic,
    TimerSettings,
    TimerState,
    ideal_fire_times,
    tick_ceil,
    validate_hardware,
    validate_settings,
)
from .gswitch import GSwitch
from .onboard import TimerBank

__all__ = [
    "COMMAND_KINDS",
    "EVENT_KINDS",
    "TIME_TOL_S",
    "GSwitch",
    "HardwareModel",
    "SettingsError",
    "SettingsLimits",
    "TimerBank",
    "TimerEvent",
    "TimerLogic",
    "TimerSettings",
    "TimerState",
    "ideal_fire_times",
    "tick_ceil",
    "validate_hardware",
    "validate_settings",
]
