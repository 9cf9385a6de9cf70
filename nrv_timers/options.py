"""The timer settings as command-line options: the one definition every command and node shares.

``--threshold-g``, ``--t-sep-s`` and ``--t-cd-s`` are declared by :func:`add_timer_options` on the
parser a command or node gives (this module imports no argparse), and read back by
:func:`settings_from_args` over the settings they change; their ranges are the timer's own
(:class:`nrv_timers.core.SettingsLimits`, checked by :func:`nrv_timers.core.validate_settings`),
written nowhere else.
"""
from __future__ import annotations

from dataclasses import replace

from .core import SettingsError, SettingsLimits, TimerSettings, validate_settings

#: the timer settings and their options
TIMER_OPTIONS = {"threshold_g": "--threshold-g", "t_sep_s": "--t-sep-s", "t_cd_s": "--t-cd-s"}
_WHAT = {"threshold_g": "g-switch arming threshold on A_x, g",
         "t_sep_s": "separation timer, s after the g-switch arms",
         "t_cd_s": "chute timer, s after separation"}


def add_timer_options(ap, defaults: TimerSettings | None = None, *, default_text="the mission's", prefix=""):
    """Declare the three timer options on ``ap`` (a parser or argument group). ``defaults``: the
    values an absent option takes (None: absent = None, the caller's own default, described by
    ``default_text``); ``prefix`` goes in front of each help text (e.g. "start: ")."""
    lim = SettingsLimits()
    for f, opt in TIMER_OPTIONS.items():
        lo, hi = getattr(lim, f)
        d = None if defaults is None else float(getattr(defaults, f))
        ap.add_argument(opt, type=float, default=d,
                        help=f"{prefix}{_WHAT[f]}, within [{lo:g}, {hi:g}] (default {default_text if d is None else f'{d:g}'})")


def settings_from_args(args, base: TimerSettings) -> TimerSettings:
    """``base`` with the timer options that were given; a value the timer refuses raises
    :class:`SettingsError` whose field is the option (``--t-sep-s``)."""
    given = {f: float(getattr(args, f)) for f in TIMER_OPTIONS if getattr(args, f, None) is not None}
    s = replace(base, **given)
    try:
        validate_settings(s)
    except SettingsError as e:
        raise SettingsError(TIMER_OPTIONS.get(e.field, e.field), e.value, e.reason) from None
    return s
