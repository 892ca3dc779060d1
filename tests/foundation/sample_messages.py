"""Deterministic, fully populated example messages of every type, built from the typestore's
field definitions, so tests can compare every field after a round trip."""
import dataclasses

import numpy as np
from rosbags.typesys.base import Nodetype

from gm_detect import bag

GM_TYPES = sorted(t for t in bag.typestore().types if t.startswith("gm_msgs/msg/"))

_NUMPY = {"float32": np.float32, "float64": np.float64, "int8": np.int8, "uint8": np.uint8,
          "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
          "int64": np.int64, "uint64": np.uint64, "byte": np.uint8, "char": np.uint8, "bool": np.bool_}


def _base(kind, seed):
    if kind == "string":
        return f"s{seed}"
    if kind == "bool":
        return seed % 2 == 1
    if kind.startswith("float"):
        return float(seed) + 0.25
    return seed % 100


def example(msgtype: str, seed: int = 3):
    """A rosbags dataclass of `msgtype` with every field set (sequences of length 2)."""
    ts = bag.typestore()
    _, fields = ts.fielddefs[msgtype]
    values = {}
    for i, (name, (node, details)) in enumerate(fields):
        s = seed + i
        if node == Nodetype.BASE:
            values[name] = _base(details[0], s)
        elif node == Nodetype.NAME:
            values[name] = example(details, s)
        else:
            (inner_node, inner), length = details
            n = length if node == Nodetype.ARRAY else 2
            if inner_node == Nodetype.BASE and inner[0] in _NUMPY:
                values[name] = (np.arange(s, s + n) % 2 if inner[0] == "bool" else np.arange(s, s + n)).astype(_NUMPY[inner[0]])
            elif inner_node == Nodetype.BASE:
                values[name] = [_base(inner[0], s + k) for k in range(n)]
            else:
                values[name] = [example(inner, s + k) for k in range(n)]
    if msgtype == "builtin_interfaces/msg/Time":
        values["nanosec"] = int(values["nanosec"]) % 1_000_000_000
    return ts.types[msgtype](**values)


def as_plain(msg):
    """Nested plain-Python view of a rosbags dataclass, rclpy message or mcap_ros2 object."""
    if isinstance(msg, (str, bool, int, float)):
        return msg
    if isinstance(msg, (np.ndarray, list, tuple, bytes, bytearray)) or type(msg).__name__ == "array":
        return [as_plain(x) for x in msg]
    if isinstance(msg, np.generic):
        return msg.item()
    if hasattr(msg, "get_fields_and_field_types"):  # rclpy message
        return {k: as_plain(getattr(msg, k)) for k in msg.get_fields_and_field_types()}
    if dataclasses.is_dataclass(msg):  # rosbags message: the typestore's fields, not constants
        names = [name for name, _ in bag.typestore().fielddefs[msg.__msgtype__][1]]
        return {k: as_plain(getattr(msg, k)) for k in names}
    if hasattr(msg, "__slots__"):  # mcap_ros2 dynamic message
        return {k: as_plain(getattr(msg, k)) for k in msg.__slots__}
    return {k: as_plain(v) for k, v in vars(msg).items() if not k.startswith("_")}
