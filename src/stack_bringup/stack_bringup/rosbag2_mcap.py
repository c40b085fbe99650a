"""MCAP files as rosbag2 writes them (storage plugin ``mcap``, profile ``ros2``), and reading them back.

What makes a file one that ``ros2 bag info`` / ``ros2 bag play``, Foxglove and PlotJuggler open
as a ROS 2 bag (the ``ros2`` profile of the MCAP specification, and rosbag2_storage_mcap of
Jazzy):

* the header's profile is ``ros2``; messages are the CDR bytes as they travelled
  (channel ``message_encoding`` ``cdr``), ``log_time`` the receive time, ``publish_time``
  the time the sender gives (here: the sample stamp, docs/INTERFACES.md);
* one schema per type, named ``pkg/msg/Type``, encoding ``ros2msg``, whose data is the
  type's ``.msg`` text followed by every type it depends on, depth first in sorted order,
  each after a line of 80 ``=`` and ``MSG: pkg/Type`` (:func:`message_definition`, rosbag2's
  message definition cache, read from the share directories of the message packages);
* channel metadata ``offered_qos_profiles`` (the publishers' QoS as rosbag2's YAML, policies
  as strings as Jazzy writes them: :func:`qos_profiles_yaml`) and ``topic_type_hash``
  (the type's RIHS01 hash from the package's type description);
* a metadata record ``rosbag2`` with ``serialized_metadata`` (the bag's metadata.yaml content,
  version 9) written on close, as rosbag2 does.

Crash safety: the chunks go straight to the file descriptor (no user-space buffer), each
when it reaches ``chunk_size`` bytes or at :meth:`BagWriter.flush`; after a kill -9 every
complete chunk is readable (:func:`read_bag` reads such a file to its last complete
chunk), and what is lost is the chunk in progress: at most ``chunk_size`` bytes of
messages, or what arrived since the last flush.

Run information of this project's bringup (robot, controller, mode, ...) travels in a
metadata record ``stack_bringup.run`` written when the file is opened (so it survives a
crash), the outcome of the run (exit codes, CPU) in ``stack_bringup.outcome`` on close.
"""
from __future__ import annotations

import io
import json
import os
import re
import struct
import sys
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Iterator

DELIMITER = "=" * 80
ROS_DISTRO = "jazzy"
RUN_METADATA = "stack_bringup.run"
OUTCOME_METADATA = "stack_bringup.outcome"
_INFINITE_NS = 9_223_372_036_854_775_807          # RMW_DURATION_INFINITE
_TYPE = re.compile(r"^([a-zA-Z][a-zA-Z0-9_]*)/(?:(msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$")
# a field's type at the start of a line of a .msg ("pkg/Type[] name", "Type name"), as rosbag2 finds them
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset(("bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                         "int32", "uint32", "int64", "uint64", "string"))


class BagError(RuntimeError):
    """A type without a definition, or a file that is not a readable recording."""


# --------------------------------------------------------------------- schemas
def _share_dir(package: str) -> str:
    """The share directory of a ROS package: the ament index where it is set up (a ROS 2
    install), else the share/ beside the package's Python module (the ROS wheels of a
    virtualenv keep their .msg files in <prefix>/share/<pkg>)."""
    if os.environ.get("AMENT_PREFIX_PATH"):
        try:
            from ament_index_python.packages import get_package_share_directory
            return get_package_share_directory(package)
        except (LookupError, OSError, ValueError):
            pass
    candidates = [os.path.join(sys.prefix, "share", package)]
    try:
        import importlib.util
        spec = importlib.util.find_spec(package)
        if spec is not None and spec.origin:
            prefix = os.path.dirname(spec.origin)
            for _ in range(6):          # <prefix>/lib/pythonX.Y/site-packages/<pkg>/__init__.py
                prefix = os.path.dirname(prefix)
                candidates.append(os.path.join(prefix, "share", package))
    except (ImportError, ValueError):
        pass
    for path in candidates:
        if os.path.isdir(path):
            return path
    raise BagError(f"no share directory of package {package!r} (set AMENT_PREFIX_PATH)")


def _split_type(type_name: str) -> tuple[str, str, str]:
    m = _TYPE.match(type_name)
    if m is None:
        raise BagError(f"type name {type_name!r} is not pkg/msg/Type")
    return m.group(1), m.group(2) or "msg", m.group(3)


@lru_cache(maxsize=None)
def _msg_text(type_name: str) -> str:
    pkg, kind, name = _split_type(type_name)
    path = os.path.join(_share_dir(pkg), kind, f"{name}.msg")
    try:
        with open(path, encoding="utf-8") as fh:
            return fh.read()
    except OSError as exc:
        raise BagError(f"no definition of {type_name}: {exc}") from None


def _dependencies(text: str, package: str) -> list[str]:
    found = set()
    for m in _FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        found.add(t if "/" in t else f"{package}/{t}")
    return sorted(found)


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """The full definition of ``type_name`` (``pkg/msg/Type``) as rosbag2 stores it in a schema."""
    seen: set[str] = set()

    def text_of(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"definition of {type_name} nests too deeply")
        text = _msg_text(name)
        out = text
        for dep in _dependencies(text, _split_type(name)[0]):
            if dep not in seen:
                seen.add(dep)
                out += f"\n{DELIMITER}\nMSG: {dep}\n" + text_of(dep, depth - 1)
        return out

    return text_of(type_name, 50)


@lru_cache(maxsize=None)
def type_description_hash(type_name: str) -> str:
    """The RIHS01 hash of ``type_name`` from its package's type description (``.json``), or ""."""
    pkg, kind, name = _split_type(type_name)
    try:
        with open(os.path.join(_share_dir(pkg), kind, f"{name}.json"), encoding="utf-8") as fh:
            doc = json.load(fh)
    except (OSError, ValueError, BagError):
        return ""
    full = f"{pkg}/{kind}/{name}"
    for entry in doc.get("type_hashes", []):
        if entry.get("type_name") == full:
            return str(entry.get("hash_string", ""))
    return ""


# ------------------------------------------------------------------------- QoS
def _policy(value) -> str:
    """rclpy's policy enum -> rmw's string ('keep_last', 'best_effort', 'transient_local', ...)."""
    return getattr(value, "name", str(value)).lower()


def _duration(d) -> dict:
    ns = getattr(d, "nanoseconds", d)
    ns = _INFINITE_NS if ns is None or ns >= _INFINITE_NS else int(ns)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_profile_dict(q) -> dict:
    """One publisher's QoS (an rclpy ``QoSProfile``) as rosbag2 (version 9) serializes it."""
    return {"history": _policy(q.history), "depth": int(q.depth), "reliability": _policy(q.reliability),
            "durability": _policy(q.durability), "deadline": _duration(q.deadline),
            "lifespan": _duration(q.lifespan), "liveliness": _policy(q.liveliness),
            "liveliness_lease_duration": _duration(q.liveliness_lease_duration),
            "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions)}


def qos_profiles_yaml(profiles) -> str:
    """The ``offered_qos_profiles`` channel metadata: a YAML list of the publishers' QoS."""
    import yaml
    dicts = [p if isinstance(p, dict) else qos_profile_dict(p) for p in profiles]
    return yaml.safe_dump(dicts, sort_keys=False, default_flow_style=False) if dicts else ""


# ---------------------------------------------------------------------- writing
class _FileSink:
    """The file as the mcap writer's stream, without a user-space buffer: a chunk is in the
    kernel's hands (and survives a kill -9 of this process) once it has been written."""

    def __init__(self, path: str):
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self.pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            view = view[n:]
            self.pos += n
        return len(data)

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        os.close(self.fd)


@dataclass
class _Topic:
    channel: int
    type_name: str
    qos_yaml: str
    count: int = 0


class BagWriter:
    """Writes one MCAP file in rosbag2's layout (see the module docstring).

    ``add_topic`` registers a topic once (schema and channel); ``write`` adds a message;
    ``flush`` writes the chunk in progress (bounds the loss on a crash); ``close`` adds the
    rosbag2 metadata and the summary (indexes, statistics) and closes the file."""

    def __init__(self, path: str, chunk_size: int = 512 * 1024, compression: str = "zstd",
                 run_info: dict | None = None):
        from mcap.writer import CompressionType, Writer
        from mcap import __version__ as mcap_version

        kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in kinds:
            raise BagError(f"compression {compression!r} is not one of {list(kinds)}")
        self.path = path
        self.compression = compression
        self._sink = _FileSink(path)
        self._writer = Writer(self._sink, chunk_size=int(chunk_size), compression=kinds[compression])
        self._writer.start(profile="ros2", library=f"stack_bringup.rosbag2_mcap (mcap-python {mcap_version})")
        self._schemas: dict[str, int] = {}
        self.topics: dict[str, _Topic] = {}
        self.first_ns = self.last_ns = None
        self.run_info = dict(run_info or {})
        if self.run_info:
            self._writer.add_metadata(RUN_METADATA, {k: str(v) for k, v in self.run_info.items()})
        self.closed = False

    def add_topic(self, topic: str, type_name: str, offered_qos=()) -> int:
        """The channel of ``topic`` (registered on the first call)."""
        t = self.topics.get(topic)
        if t is not None:
            return t.channel
        schema = self._schemas.get(type_name)
        if schema is None:
            schema = self._writer.register_schema(type_name, "ros2msg", message_definition(type_name).encode())
            self._schemas[type_name] = schema
        qos_yaml = qos_profiles_yaml(offered_qos)
        channel = self._writer.register_channel(topic, "cdr", schema, {
            "offered_qos_profiles": qos_yaml, "topic_type_hash": type_description_hash(type_name)})
        self.topics[topic] = _Topic(channel, type_name, qos_yaml)
        return channel

    def write(self, topic: str, log_time: int, publish_time: int, data: bytes) -> None:
        t = self.topics[topic]
        self._writer.add_message(t.channel, log_time, data, publish_time)
        t.count += 1
        if self.first_ns is None or log_time < self.first_ns:
            self.first_ns = log_time
        if self.last_ns is None or log_time > self.last_ns:
            self.last_ns = log_time

    def flush(self) -> None:
        """Write the chunk in progress (if any) to the file."""
        self._writer.flush()

    def add_metadata(self, name: str, values: dict) -> None:
        self._writer.add_metadata(name, {k: str(v) for k, v in values.items()})

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._writer.add_metadata("rosbag2", {"serialized_metadata": self._bag_metadata_yaml()})
        self._writer.finish()
        self._sink.close()

    def _bag_metadata_yaml(self) -> str:
        """metadata.yaml's content (rosbag2 version 9), which rosbag2 keeps in the file too."""
        import yaml
        start = self.first_ns or 0
        duration = (self.last_ns - start) if self.last_ns is not None else 0
        total = sum(t.count for t in self.topics.values())
        topics = [{"topic_metadata": {"name": name, "type": t.type_name, "serialization_format": "cdr",
                                      "offered_qos_profiles": yaml.safe_load(t.qos_yaml) or [],
                                      "type_description_hash": type_description_hash(t.type_name)},
                   "message_count": t.count} for name, t in self.topics.items()]
        base = os.path.basename(self.path)
        doc = {"version": 9, "storage_identifier": "mcap", "duration": {"nanoseconds": duration},
               "starting_time": {"nanoseconds_since_epoch": start}, "message_count": total,
               "topics_with_message_count": topics, "compression_format": "", "compression_mode": "",
               "relative_file_paths": [base],
               "files": [{"path": base, "starting_time": {"nanoseconds_since_epoch": start},
                          "duration": {"nanoseconds": duration}, "message_count": total}],
               "custom_data": {k: str(v) for k, v in self.run_info.items()}, "ros_distro": ROS_DISTRO}
        # the mapping metadata.yaml holds under rosbag2_bagfile_information, as rosbag2 puts it here
        return yaml.safe_dump(doc, sort_keys=False)


class MemoryBag:
    """The same interface as :class:`BagWriter`, keeping the messages in memory (a run
    recorded without a file: ``bringup --no-record``); :meth:`recording` reads it back."""

    def __init__(self, run_info: dict | None = None):
        self.run_info = dict(run_info or {})
        self.topics: dict[str, _Topic] = {}
        self._messages: list[tuple[str, int, int, bytes]] = []
        self._metadata: dict[str, dict] = {}
        self.closed = False

    def add_topic(self, topic: str, type_name: str, offered_qos=()) -> int:
        if topic not in self.topics:
            self.topics[topic] = _Topic(len(self.topics) + 1, type_name, "")
        return self.topics[topic].channel

    def write(self, topic, log_time, publish_time, data) -> None:
        self._messages.append((topic, log_time, publish_time, bytes(data)))
        self.topics[topic].count += 1

    def flush(self) -> None:
        pass

    def add_metadata(self, name: str, values: dict) -> None:
        self._metadata[name] = {k: str(v) for k, v in values.items()}

    def close(self) -> None:
        self.closed = True

    def recording(self) -> "Recording":
        meta = dict(self._metadata)
        if self.run_info:
            meta[RUN_METADATA] = {k: str(v) for k, v in self.run_info.items()}
        types = {name: t.type_name for name, t in self.topics.items()}
        msgs = self._messages
        return Recording("(memory)", meta, types, lambda: iter(msgs), complete=True)


# ---------------------------------------------------------------------- reading
@dataclass
class Recording:
    """A recording as the report reads it: ``messages()`` yields (topic, log_time,
    publish_time, data) in the order they were written; ``metadata`` maps record names to
    their key-values; ``complete`` is False for a file without summary (a crashed recorder),
    read up to its last complete chunk."""
    path: str
    metadata: dict
    types: dict
    _iterate: object = field(repr=False)
    complete: bool = True
    error: str = ""

    def messages(self) -> Iterator[tuple[str, int, int, bytes]]:
        return self._iterate()

    def run_info(self) -> dict:
        return dict(self.metadata.get(RUN_METADATA, {}))

    def outcome(self) -> dict:
        return dict(self.metadata.get(OUTCOME_METADATA, {}))


def read_bag(path: str) -> Recording:
    """Open an MCAP recording: indexed when it was closed, else read linearly up to the last
    complete chunk (see the module docstring)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    except Exception as exc:  # noqa: BLE001 - no footer/summary: the recorder did not close the file
        summary = None
        why = f"{type(exc).__name__}: {exc}"
    if summary is not None:
        types = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()
                 if ch.schema_id in summary.schemas}

        def indexed():
            return _scan(path, {"types": {}, "meta": {}})

        return Recording(path, meta, types, indexed, complete=True)
    return _read_linear(path, why)


def _scan(path: str, state: dict) -> Iterator[tuple[str, int, int, bytes]]:
    """(topic, log_time, publish_time, data) of every message in the order written, read
    one chunk at a time (a closed file too: mcap's indexed reader, asked for file order,
    decompresses every chunk before it yields the first message: 0.8 GB for a 4-minute
    run).  Topics' types and metadata records go into ``state["types"]`` and
    ``state["meta"]``; a truncated record (a file cut off by a crash) ends the iteration,
    its error in ``state["error"]``.  The messages inside a chunk are cut out of it with
    ``struct`` (:func:`_chunk_messages`): mcap's record objects cost ~100 µs a message
    (2 minutes for the 1.2 million messages of a 4-minute run)."""
    from mcap.records import Channel, Chunk, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    schemas: dict[int, str] = {}
    channels: dict[int, str] = {}

    def add_channel(record) -> None:
        channels[record.id] = record.topic
        state["types"][record.topic] = schemas.get(record.schema_id, "")

    def add_schema(record) -> None:
        schemas[record.id] = record.name

    with open(path, "rb") as fh:
        try:
            for record in StreamReader(fh, skip_magic=False, emit_chunks=True).records:
                if isinstance(record, Chunk):
                    yield from _chunk_messages(record, channels, add_channel, add_schema)
                elif isinstance(record, Message):
                    yield channels[record.channel_id], record.log_time, record.publish_time, record.data
                elif isinstance(record, Channel):
                    add_channel(record)
                elif isinstance(record, Schema):
                    add_schema(record)
                elif isinstance(record, Metadata):
                    state["meta"][record.name] = dict(record.metadata)
        except Exception as exc:  # noqa: BLE001 - the end of what was written before the crash
            state["error"] = f"read up to a truncated record ({type(exc).__name__}: {exc})"


#: MCAP's opcodes of the records a chunk holds, and a Message record's fixed fields
#: (channel id u16, sequence u32, log_time u64, publish_time u64: the MCAP specification)
_SCHEMA, _CHANNEL, _MESSAGE = 0x03, 0x04, 0x05
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")


def _chunk_messages(chunk, channels: dict, add_channel, add_schema):
    """The messages of one chunk, decompressed whole (its records in order: a Channel or
    Schema inside the chunk is registered before the messages that follow it)."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Channel, Schema

    if chunk.compression == "zstd":
        import zstandard
        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        import lz4.frame
        data = lz4.frame.decompress(chunk.data)
    elif not chunk.compression:
        data = bytes(chunk.data)
    else:
        raise BagError(f"chunk compression {chunk.compression!r} is not supported")
    record_head, message_head = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
    pos, end = 0, len(data)
    while pos < end:
        opcode, length = record_head(data, pos)
        body = pos + 9
        pos = body + length
        if pos > end:
            raise BagError("a record runs past the end of its chunk")
        if opcode == _MESSAGE:
            channel_id, _, log_time, publish_time = message_head(data, body)
            yield channels[channel_id], log_time, publish_time, data[body + 22:pos]
        elif opcode in (_CHANNEL, _SCHEMA):
            stream = ReadDataStream(io.BytesIO(data[body:pos]))
            if opcode == _CHANNEL:
                add_channel(Channel.read(stream))
            else:
                add_schema(Schema.read(stream))


def _read_linear(path: str, why: str) -> Recording:
    """Every record up to the first incomplete one (a file cut off by a crash): one pass for
    the topics, the metadata and where the file ends; the messages are read again, as
    streamed, whenever they are asked for."""
    state: dict = {"types": {}, "meta": {}, "error": why}
    messages = sum(1 for _ in _scan(path, state))
    if not messages and not state["types"]:
        raise BagError(f"{path}: not a readable MCAP recording ({state['error']})")
    return Recording(path, state["meta"], state["types"], lambda: _scan(path, {"types": {}, "meta": {}}),
                     complete=False, error=state["error"])
