"""The project's topic table (docs/ros_interfaces.md) as data: names, types, QoS.

Pure module (no rclpy): used by the recorder node, replay and analyze. The table itself is
:data:`nrv_ros.common.TOPICS` (the one source the nodes build their QoS profiles from);
this module re-exports it under the names the bag tools use.
"""
from __future__ import annotations

import struct

from nrv_ros import common as rc

KEEP_ALL_RELIABLE = rc.QOS_STREAM
latched = rc.latched
BEST_EFFORT = {"history": "keep_last", "depth": 10, "reliability": "best_effort",
               "durability": "volatile"}

#: topic -> (type, QoS dict as bagio.qos_profile takes it, stamped in sim time)
TOPICS: dict[str, tuple[str, dict, bool]] = rc.TOPICS
#: dynamic project topics (one per node): std_msgs/Header, best effort, wall-clock stamps
HEARTBEAT_PREFIX = rc.T_HEARTBEAT
HEARTBEAT_TYPE = rc.HEARTBEAT_TYPE
PROJECT_PREFIX = "/nrv/"


def stamp_ns(cdr: bytes) -> int | None:
    """Sim time [ns] of a message whose first field is a builtin_interfaces/Time.

    That is every stamped project message (std_msgs/Header first) and
    rosgraph_msgs/Clock. Read straight from the CDR bytes: 4-byte encapsulation
    header, then int32 sec, uint32 nanosec (aligned at 0 after the header).
    """
    if len(cdr) < 12:
        return None
    little = cdr[1] & 1  # CDR_LE = 0x0001, CDR_BE = 0x0000 (PL variants alike)
    sec, nsec = struct.unpack_from("<iI" if little else ">iI", cdr, 4)
    if sec < 0 or nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec
