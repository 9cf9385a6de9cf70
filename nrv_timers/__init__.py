"""NRV onboard timer logic (pure numpy core; the ROS 2 node lives in ``timer_node``)."""

from .core import (
    COMMAND_KINDS,
    EVENT_KINDS,
    TIME_TOL_S,
    HardwareModel,
    SettingsError,
    SettingsLimits,
    TimerBank,
    TimerEvent,
    TimerSettings,
    TimerState,
    ideal_fire_times,
    tick_ceil,
    validate_hardware,
    validate_settings,
)

__all__ = [
    "COMMAND_KINDS",
    "EVENT_KINDS",
    "TIME_TOL_S",
    "HardwareModel",
    "SettingsError",
    "SettingsLimits",
    "TimerBank",
    "TimerEvent",
    "TimerSettings",
    "TimerState",
    "ideal_fire_times",
    "tick_ceil",
    "validate_hardware",
    "validate_settings",
]
