"""The project's topic table (docs/ros_interfaces.md) as data: names, types, QoS.

Pure module (no rclpy): used by the recorder node, replay and analyze.
"""
from __future__ import annotations

import struct

KEEP_ALL_RELIABLE = {"history": "keep_all", "depth": 0, "reliability": "reliable",
                     "durability": "volatile"}


def latched(depth: int) -> dict:
    return {"history": "keep_last", "depth": depth, "reliability": "reliable",
            "durability": "transient_local"}


BEST_EFFORT = {"history": "keep_last", "depth": 10, "reliability": "best_effort",
               "durability": "volatile"}

#: topic -> (type, QoS dict as bagio.qos_profile takes it, stamped in sim time)
TOPICS: dict[str, tuple[str, dict, bool]] = {
    "/clock": ("rosgraph_msgs/msg/Clock", KEEP_ALL_RELIABLE, True),
    "/nrv/vehicle_state": ("nrv_msgs/msg/VehicleState", KEEP_ALL_RELIABLE, True),
    "/nrv/flight_event": ("nrv_msgs/msg/FlightEvent", latched(100), True),
    "/nrv/flight_summary": ("nrv_msgs/msg/FlightSummary", latched(1), True),
    "/nrv/timer_status": ("nrv_msgs/msg/TimerStatus", latched(1), True),
    "/nrv/timer_command": ("nrv_msgs/msg/TimerCommand", latched(10), True),
    "/nrv/timer_settings": ("nrv_msgs/msg/TimerSettings", latched(1), False),
}
#: dynamic project topics (one per node): std_msgs/Header, best effort, wall-clock stamps
HEARTBEAT_PREFIX = "/nrv/heartbeat/"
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
