"""Header stamps (builtin_interfaces/Time) <-> integer nanoseconds.

One place for the conversion every package does: it reads and writes only ``sec`` and ``nanosec``,
so it serves rclpy messages and rosbags dataclasses alike (no ROS import here).
"""
from __future__ import annotations

NS_PER_S = 1_000_000_000


def ns_from_stamp(stamp) -> int:
    """builtin_interfaces/Time -> nanoseconds (int: epoch nanoseconds exceed float64's 53 bits)."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def sec_nanosec(ns: int) -> tuple[int, int]:
    """Nanoseconds -> (sec, nanosec) of a builtin_interfaces/Time."""
    return int(ns // NS_PER_S), int(ns % NS_PER_S)
