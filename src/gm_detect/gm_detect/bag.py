"""Bag I/O without ROS tools: rosbag2 bags with MCAP storage, written and read with `rosbags`.

The gm_msgs `.msg` files are registered into a rosbags typestore (on top of ROS 2 Jazzy's
standard types), so every bag written here embeds full message definitions and any ROS 2
tool, Foxglove or `mcap` + `mcap_ros2` can decode it.

Errors a user can cause (missing path, not a bag, truncated or corrupt file, unknown message
type, missing topic) raise `BagError` with a one-line message naming the problem.
"""
from __future__ import annotations

import functools
import os
import pathlib
from dataclasses import dataclass
from typing import Any, Iterable, Iterator

from rosbags.rosbag2 import Reader, Writer
from rosbags.rosbag2.enums import StoragePlugin
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from gm_estimator.stamps import ns_from_stamp, sec_nanosec  # noqa: F401 (ns_from_stamp: re-exported)

GM_MSGS_PACKAGE = "gm_msgs"
BAG_VERSION = 9  # rosbag2 metadata version written (Jazzy reads 9)
FLUSH_CHUNK_BYTES = 256 * 1024  # flush a chunk to disk once this much is pending (bounds SIGKILL loss)


class BagError(RuntimeError):
    """A bag cannot be used; the message is one line naming the problem and the path."""


def _msg_dirs() -> list[pathlib.Path]:
    """Folders that may hold gm_msgs' `.msg` files: the installed share dir, then the source tree."""
    dirs = []
    try:
        from ament_index_python.packages import get_package_share_directory

        dirs.append(pathlib.Path(get_package_share_directory(GM_MSGS_PACKAGE)) / "msg")
    except Exception:  # not installed through ament: fall back to the source tree
        pass
    dirs.append(pathlib.Path(__file__).resolve().parents[2] / GM_MSGS_PACKAGE / "msg")
    return dirs


@functools.lru_cache(maxsize=1)
def typestore():
    """The rosbags typestore: ROS 2 Jazzy standard types plus every gm_msgs message."""
    store = get_typestore(Stores.ROS2_JAZZY)
    for folder in _msg_dirs():
        files = sorted(folder.glob("*.msg"))
        if files:
            types: dict = {}
            for f in files:
                types.update(get_types_from_msg(f.read_text(), f"{GM_MSGS_PACKAGE}/msg/{f.stem}"))
            store.register(types)
            return store
    raise BagError(f"no gm_msgs .msg files found in {', '.join(map(str, _msg_dirs()))}")


def msg_class(msgtype: str):
    """rosbags dataclass of a message type such as 'gm_msgs/msg/CameraDelta'."""
    try:
        return typestore().types[msgtype]
    except KeyError:
        raise BagError(f"unknown message type {msgtype!r}") from None


def serialize(msg: Any) -> bytes:
    """CDR bytes of a rosbags message dataclass (what rclpy publishes and bags store)."""
    return bytes(typestore().serialize_cdr(msg, msg.__msgtype__))


def deserialize(data: bytes, msgtype: str) -> Any:
    """rosbags message dataclass from CDR bytes."""
    return typestore().deserialize_cdr(data, msgtype)


class BagWriter:
    """Writes a rosbag2 bag (MCAP storage) topic by topic; use as a context manager.

    A connection is added the first time a topic is written (its type taken from the message
    or given explicitly for raw bytes). Pending data is flushed to disk in chunks of
    `FLUSH_CHUNK_BYTES` and on `flush()`, so a killed writer loses at most one chunk; `close()`
    writes the index and `metadata.yaml`.
    """

    def __init__(self, path: str | os.PathLike, overwrite: bool = False):
        self.path = pathlib.Path(path)
        if self.path.exists():
            if not overwrite:
                raise BagError(f"{self.path}: exists already (pass overwrite to replace it)")
            import shutil

            shutil.rmtree(self.path) if self.path.is_dir() else self.path.unlink()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self._closed = False

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Declare a topic (done implicitly by `write`)."""
        if topic in self._connections:
            if self._connections[topic].msgtype != msgtype:
                raise BagError(f"{topic}: written as {self._connections[topic].msgtype}, now {msgtype}")
            return
        msg_class(msgtype)  # fail early with a clear error for unknown types
        self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=typestore())
        self.counts[topic] = 0

    def write(self, topic: str, msg: Any, stamp_ns: int) -> None:
        """Write a rosbags message dataclass at log time `stamp_ns` (nanoseconds)."""
        self.write_raw(topic, msg.__msgtype__, serialize(msg), stamp_ns)

    def write_raw(self, topic: str, msgtype: str, data: bytes, stamp_ns: int) -> None:
        """Write already serialized CDR bytes (as received by a raw rclpy subscription)."""
        if self._closed:
            raise BagError(f"{self.path}: writer is closed")
        self.add_topic(topic, msgtype)
        self._writer.write(self._connections[topic], int(stamp_ns), data)
        self.counts[topic] += 1
        storage = self._writer.storage
        if storage.chunk.bio.tell() > FLUSH_CHUNK_BYTES:
            self.flush()

    def flush(self) -> None:
        """Push the pending chunk to disk (it survives a SIGKILL from now on)."""
        storage = self._writer.storage
        if storage is not None and storage.chunk.bio.tell():
            storage.close_chunk()
        if storage is not None:
            storage.bio.flush()
            os.fsync(storage.bio.fileno())

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.close()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    msgtype: str
    count: int


class BagReader:
    """Reads a rosbag2 bag (MCAP or sqlite3 storage) with rosbags; use as a context manager.

    Messages are decoded with the gm typestore; types the typestore lacks are registered from
    the definitions embedded in the bag.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = pathlib.Path(path)
        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag")
        if self.path.is_file() and self.path.suffix == ".mcap":
            self.path = self.path.parent
        if not (self.path / "metadata.yaml").exists():
            if any(self.path.glob("*.mcap")):
                raise BagError(f"{self.path}: bag was not closed (no metadata.yaml; writer killed?) - "
                               f"run 'gm-bag recover {self.path}'")
            raise BagError(f"{self.path}: not a rosbag2 bag (no metadata.yaml)")
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except Exception as exc:  # rosbags raises several types for damaged files
            raise BagError(f"{self.path}: cannot open bag ({_one_line(exc)})") from None
        store = typestore()
        for conn in self._reader.connections:
            if conn.msgtype not in store.types:
                self._register_embedded(conn)

    def _register_embedded(self, conn) -> None:
        msgdef = getattr(conn, "msgdef", None)
        text = getattr(msgdef, "data", "") if msgdef is not None else ""
        if not text:
            raise BagError(f"{self.path}: topic {conn.topic} has unknown message type {conn.msgtype} "
                           "and the bag carries no definition for it")
        try:
            from rosbags.typesys.msg import get_types_from_msg as parse
            typestore().register(parse(text, conn.msgtype))
        except Exception as exc:
            raise BagError(f"{self.path}: topic {conn.topic} has unknown message type {conn.msgtype} "
                           f"({_one_line(exc)})") from None

    def topics(self) -> dict[str, TopicInfo]:
        return {c.topic: TopicInfo(c.topic, c.msgtype, c.msgcount) for c in self._reader.connections}

    def require(self, topics: Iterable[str]) -> None:
        """Raise BagError naming every requested topic the bag lacks."""
        missing = sorted(set(topics) - set(self.topics()))
        if missing:
            raise BagError(f"{self.path}: missing topic(s) {', '.join(missing)} "
                           f"(bag has {', '.join(sorted(self.topics())) or 'none'})")

    @property
    def duration_ns(self) -> int:
        return int(self._reader.duration)

    @property
    def start_ns(self) -> int:
        return int(self._reader.start_time)

    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, str, int, bytes]]:
        """(topic, msgtype, log time ns, CDR bytes) in log-time order."""
        conns = self._reader.connections
        if topics is not None:
            wanted = set(topics)
            self.require(wanted)
            conns = [c for c in conns if c.topic in wanted]
        read = 0
        try:
            for conn, stamp, data in self._reader.messages(connections=conns):
                read += 1
                yield conn.topic, conn.msgtype, stamp, bytes(data)
        except BagError:
            raise
        except Exception as exc:
            raise BagError(f"{self.path}: bag is truncated or corrupt ({_one_line(exc)})") from None
        expected = sum(c.msgcount for c in conns)
        if read != expected:  # a damaged data section can read as "no messages" silently
            raise BagError(f"{self.path}: bag is corrupt: its index lists {expected} messages, "
                           f"{read} are readable")

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, Any]]:
        """(topic, log time ns, rosbags message dataclass) in log-time order."""
        for topic, msgtype, stamp, data in self.raw_messages(topics):
            try:
                msg = deserialize(data, msgtype)
            except Exception as exc:
                raise BagError(f"{self.path}: cannot decode a {msgtype} message on {topic} "
                               f"({_one_line(exc)})") from None
            yield topic, stamp, msg

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


# --- small builders for common message parts (rosbags dataclasses) ---------------------------

def stamp_from_ns(ns: int):
    """builtin_interfaces/Time from nanoseconds."""
    sec, nanosec = sec_nanosec(ns)
    return msg_class("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


def header(stamp_ns: int, frame_id: str):
    """std_msgs/Header."""
    return msg_class("std_msgs/msg/Header")(stamp=stamp_from_ns(stamp_ns), frame_id=frame_id)


def pose(R, t):
    """geometry_msgs/Pose from a rotation matrix (3, 3) and a position (3,) m."""
    from gm_estimator.geometry import matrix_to_quat

    q = matrix_to_quat(R)
    Point, Quat = msg_class("geometry_msgs/msg/Point"), msg_class("geometry_msgs/msg/Quaternion")
    return msg_class("geometry_msgs/msg/Pose")(
        position=Point(x=float(t[0]), y=float(t[1]), z=float(t[2])),
        orientation=Quat(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))


def recover(path: str | os.PathLike, out: str | os.PathLike | None = None) -> dict[str, int]:
    """Rebuild a complete bag from an unclosed one (writer killed): keeps every message of every
    chunk that reached the disk. Writes `out` (default: `<path>.recovered`); returns counts."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    src = pathlib.Path(path)
    files = sorted(src.glob("*.mcap")) if src.is_dir() else [src]
    if not files or not files[0].exists():
        raise BagError(f"{src}: no .mcap file to recover")
    dst = pathlib.Path(out) if out else src.with_name(src.name + ".recovered")
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with open(files[0], "rb") as f, BagWriter(dst) as writer:
        try:
            for rec in StreamReader(f).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message) and rec.channel_id in channels:
                    ch = channels[rec.channel_id]
                    schema = schemas[ch.schema_id]
                    if schema.name not in typestore().types:
                        typestore().register(get_types_from_msg(schema.data.decode(), schema.name))
                    writer.write_raw(ch.topic, schema.name, rec.data, rec.log_time)
        except (McapError, EOFError, ValueError, OSError):
            pass  # the unflushed tail of a killed writer ends the stream
    return dict(writer.counts)
