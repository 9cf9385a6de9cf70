"""The project's topic table (docs/ros_interfaces.md) as data: names, types, QoS.

Pure module (no rclpy): used by the recorder node, replay and analyze.
"""
from __future__ import annotations

import struct

from nrv_ros import common as rc

KEEP_ALL_RELIABLE = {"history": "keep_all", "depth": 0, "reliability": "reliable",
                     "durability": "volatile"}


def latched(depth: int) -> dict:
    return {"history": "keep_last", "depth": depth, "reliability": "reliable",
            "durability": "transient_local"}


BEST_EFFORT = {"history": "keep_last", "depth": 10, "reliability": "best_effort",
               "durability": "volatile"}

#: topic -> (type, QoS dict as bagio.qos_profile takes it, stamped in sim time); the names and
#: depths are the contract's (nrv_ros.common, docs/ros_interfaces.md)
TOPICS: dict[str, tuple[str, dict, bool]] = {
    rc.T_CLOCK: ("rosgraph_msgs/msg/Clock", KEEP_ALL_RELIABLE, True),
    rc.T_STATE: ("nrv_msgs/msg/VehicleState", KEEP_ALL_RELIABLE, True),
    rc.T_EVENT: ("nrv_msgs/msg/FlightEvent", latched(rc.QOS_DEPTH[rc.T_EVENT]), True),
    rc.T_SUMMARY: ("nrv_msgs/msg/FlightSummary", latched(rc.QOS_DEPTH[rc.T_SUMMARY]), True),
    rc.T_STATUS: ("nrv_msgs/msg/TimerStatus", latched(rc.QOS_DEPTH[rc.T_STATUS]), True),
    rc.T_COMMAND: ("nrv_msgs/msg/TimerCommand", latched(rc.QOS_DEPTH[rc.T_COMMAND]), True),
    rc.T_SETTINGS: ("nrv_msgs/msg/TimerSettings", latched(rc.QOS_DEPTH[rc.T_SETTINGS]), False),
}
#: dynamic project topics (one per node): std_msgs/Header, best effort, wall-clock stamps
HEARTBEAT_PREFIX = rc.T_HEARTBEAT
HEARTBEAT_TYPE = "std_msgs/msg/Header"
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
