"""Shared pytest configuration for the NRV test suite.

ROS 2 isolation (issue 2): every test run talks DDS on loopback only and on its own
ROS_DOMAIN_ID, so two runs on one machine (or a developer's nodes) never see each other.
The settings are put in os.environ, so every process a test starts inherits them.
"""
from __future__ import annotations

import fcntl
import os
import random
import tempfile

import pytest

# Domain ids a test run may use (ROS 2 on Linux: 0..101 avoid the ephemeral port range;
# 0 is everybody's default, so it is left out).
DOMAIN_ID_MIN, DOMAIN_ID_MAX = 1, 101


def _claim_domain_id() -> tuple[int, object]:
    """Pick a free domain id in [1, 101], derived from the pid and randomness.

    Each id is claimed with an exclusive lock file in the temp dir for the whole run, so
    concurrent test runs on one machine get different ids. Returns (id, open lock file).
    """
    n = DOMAIN_ID_MAX - DOMAIN_ID_MIN + 1
    start = (os.getpid() + random.SystemRandom().randrange(n)) % n
    lock_dir = tempfile.gettempdir()
    for k in range(n):
        domain_id = DOMAIN_ID_MIN + (start + k) % n
        path = os.path.join(lock_dir, f'nrv-ros-domain-{domain_id}.lock')
        f = open(path, 'a+')
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        f.seek(0)
        f.truncate()
        f.write(f'{os.getpid()}\n')
        f.flush()
        return domain_id, f
    # every id is taken by other runs: fall back to an unlocked random pick
    return DOMAIN_ID_MIN + start, None


def _set_dds_profile(mp) -> None:
    """The project's Fast DDS profile (every socket on 127.0.0.1, docs/ros.md) for everything
    the tests start, as scripts/env.sh sets it, unless the user chose a profile."""
    from nrv_ros.common import DDS_PROFILE_ENV, dds_defaults
    env = dict(os.environ)
    dds_defaults(env)
    if env.get(DDS_PROFILE_ENV) and env[DDS_PROFILE_ENV] != os.environ.get(DDS_PROFILE_ENV):
        mp.setenv(DDS_PROFILE_ENV, env[DDS_PROFILE_ENV])


@pytest.fixture(scope='session', autouse=True)
def ros_domain_id():
    """The ROS_DOMAIN_ID of this test run (also exported to os.environ for child processes).

    Also defaults ROS_AUTOMATIC_DISCOVERY_RANGE to LOCALHOST unless the user set it, and the
    Fast DDS profile (FASTRTPS_DEFAULT_PROFILES_FILE) as scripts/env.sh does.
    Set NRV_TEST_ROS_DOMAIN_ID to force a particular id.
    """
    forced = os.environ.get('NRV_TEST_ROS_DOMAIN_ID')
    lock = None
    if forced:
        domain_id = int(forced)
    else:
        domain_id, lock = _claim_domain_id()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_DOMAIN_ID', str(domain_id))
        if not os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE'):
            mp.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        _set_dds_profile(mp)
        try:
            yield domain_id
        finally:
            if lock is not None:
                lock.close()
