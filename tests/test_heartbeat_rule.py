"""The heartbeat watcher's silence rule (nrv_ros.common.Heartbeat.silent): a peer is judged
silent only while the watcher itself is being scheduled. The simulator's worker thread asks
right after a stall, before the executor has run the watcher's own beat or taken the peers'
queued beats: an overdue own beat counts as the same stall (seen: a false "timer node silent"
fault when the recorder was killed mid-flight with the live view on a loaded machine)."""
from __future__ import annotations

import time

from nrv_ros.common import HEARTBEAT_PERIOD_S, Heartbeat


def _watcher(peer_age_s: float, own_beat_age_s: float, trust_in_s: float = -1.0) -> Heartbeat:
    hb = Heartbeat.__new__(Heartbeat)      # the rule alone: no node, no DDS
    now = time.monotonic()
    hb.last_seen = {"timers": now - peer_age_s}
    hb.left = set()
    hb._last_beat = now - own_beat_age_s
    hb.trust_from = now + trust_in_s
    hb._declined = {}
    return hb


def test_a_peer_silent_while_the_watcher_runs_is_silent():
    assert _watcher(peer_age_s=3.0, own_beat_age_s=0.1).silent("timers", 1.25)


def test_a_recent_peer_is_not_silent():
    assert not _watcher(peer_age_s=0.4, own_beat_age_s=0.1).silent("timers", 1.25)


def test_an_overdue_own_beat_means_the_watcher_stalled():
    assert not _watcher(peer_age_s=3.0, own_beat_age_s=2.5 * HEARTBEAT_PERIOD_S).silent("timers", 1.25)


def test_after_a_stall_the_ages_are_trusted_again_only_later():
    assert not _watcher(peer_age_s=3.0, own_beat_age_s=0.0, trust_in_s=0.5).silent("timers", 1.25)


def test_unseen_and_departed_peers_are_never_silent():
    hb = _watcher(peer_age_s=3.0, own_beat_age_s=0.1)
    assert not hb.silent("design", 1.25)
    hb.left.add("timers")
    assert not hb.silent("timers", 1.25)


def test_a_silence_not_judged_is_timed_until_it_is():
    """declined_s (in every fault entry): how long a silence was seen but not judged (own stall)."""
    hb = _watcher(peer_age_s=3.0, own_beat_age_s=0.0, trust_in_s=0.5)
    assert hb.declined_s("timers") == 0.0
    assert not hb.silent("timers", 1.25)
    time.sleep(0.05)
    assert 0.04 < hb.declined_s("timers") < 1.0
    hb.trust_from = time.monotonic() - 1.0
    assert hb.silent("timers", 1.25) and hb.declined_s("timers") > 0.04
    hb.last_seen["timers"] = time.monotonic()           # a fresh beat clears it
    assert not hb.silent("timers", 1.25) and hb.declined_s("timers") == 0.0
