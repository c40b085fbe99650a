"""The stack's 1 kHz messages in their serialized (CDR) form, without message objects.

Why (docs/PROTOCOL.md, "Performance of the realtime mode"): building a ``sensor_msgs/JointState`` and publishing it
costs ~100 us of CPU right after the loop's 1 ms sleep on this project's machines,
publishing the same message as bytes ~55 us; on the command side, rclpy's conversion
of a received ``Float64MultiArray`` into Python objects (its layout included) costs
~95 us, parsing the bytes ~10 us.

* :class:`JointStateWriter` keeps the serialized JointState of the bridge's joints
  in a buffer and writes the stamp and the 3 n doubles into it at fixed offsets
  (``publisher.publish(bytes)`` sends serialized messages as they are).  At
  construction it checks its bytes against the middleware's own serialization
  (:func:`rclpy.serialization.serialize_message` of the same message, byte for byte
  up to the padding, which CDR leaves unspecified); where they differ (another
  middleware, another encoding) :attr:`JointStateWriter.usable` is false and the
  node publishes message objects as before.
* :func:`parse_float64_multiarray` reads a little-endian CDR ``std_msgs/Float64MultiArray``
  (the layout is walked over, ``data_offset`` and ``data`` read) and returns None for
  anything else, which the node then hands to rclpy's deserializer.

Encoding (OMG CDR, XCDR1 as ROS 2's rmw_fastrtps uses for these types): a 4-byte
encapsulation header (``00 01`` = little-endian CDR, 2 option bytes), then the
fields, each aligned to its size relative to the end of the header; a string is a
uint32 length (with its NUL) and the bytes with the NUL; a sequence a uint32 count
and its elements.
"""
from __future__ import annotations

import struct

import numpy as np

CDR_LE = b"\x00\x01"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


def _align(off: int, n: int) -> int:
    return (off + n - 1) // n * n


class JointStateWriter:
    """Serialized ``sensor_msgs/JointState`` with fixed joint names (empty ``frame_id``).

    ``fill(stamp_ns, position, velocity, effort)`` returns the message as bytes;
    ``position``/``velocity``/``effort`` are sequences of ``n`` floats."""

    def __init__(self, names):
        self.names = tuple(str(x) for x in names)
        self.n = n = len(self.names)
        body = bytearray()

        def pad(k):
            body.extend(b"\x00" * (_align(len(body), k) - len(body)))

        body += _STAMP.pack(0, 0)
        body += _U32.pack(1) + b"\x00"                   # frame_id = ""
        pad(4)
        body += _U32.pack(n)
        for name in self.names:
            raw = name.encode("utf-8") + b"\x00"
            pad(4)
            body += _U32.pack(len(raw)) + raw
        offsets = []
        for _ in range(3):
            pad(4)
            body += _U32.pack(n)
            pad(8)
            offsets.append(4 + len(body))
            body += b"\x00" * (8 * n)
        self._buf = bytearray(CDR_LE + b"\x00\x00" + bytes(body))
        self._stamp_off = 4
        self._offsets = tuple(offsets)
        self._doubles = struct.Struct(f"<{n}d")
        self.usable, self.why_not = self._check()

    def fill(self, stamp_ns: int, position, velocity, effort) -> bytes:
        buf = self._buf
        _STAMP.pack_into(buf, 4, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        pack, (op, ov, oe) = self._doubles.pack_into, self._offsets
        pack(buf, op, *position)
        pack(buf, ov, *velocity)
        pack(buf, oe, *effort)
        return bytes(buf)

    def _check(self) -> tuple[bool, str]:
        """Do these bytes read as the message, and does the middleware write the same?"""
        try:
            from rclpy.serialization import deserialize_message, serialize_message
            from sensor_msgs.msg import JointState
        except ImportError as exc:  # pragma: no cover - the node always has rclpy
            return False, f"rclpy not importable: {exc}"
        n = self.n
        pos = np.arange(1, n + 1) * 0.5
        vel = -np.arange(1, n + 1) * 0.25
        eff = np.arange(1, n + 1) * 1.0e-3
        stamp = 1_700_000_123_456_789_012
        mine = self.fill(stamp, pos, vel, eff)
        ref = JointState()
        ref.header.stamp.sec, ref.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        ref.name = list(self.names)
        ref.position, ref.velocity, ref.effort = pos.tolist(), vel.tolist(), eff.tolist()
        try:
            theirs = serialize_message(ref)
            back = deserialize_message(mine, JointState)
        except Exception as exc:  # noqa: BLE001 - any failure means: do not use the fast path
            return False, f"serialization check failed: {exc!r}"
        if len(theirs) != len(mine) or theirs[:4] != mine[:4]:
            return False, f"the middleware writes {len(theirs)} bytes with header {theirs[:4].hex()}"
        # equal up to the padding bytes, whose content CDR leaves open
        pads = self._padding_mask()
        if any(a != b for a, b, is_pad in zip(theirs, mine, pads) if not is_pad):
            return False, "the middleware's serialization differs"
        if (list(back.name) != list(self.names) or list(back.position) != pos.tolist()
                or list(back.velocity) != vel.tolist() or list(back.effort) != eff.tolist()
                or (back.header.stamp.sec, back.header.stamp.nanosec) != divmod(stamp, 1_000_000_000)):
            return False, "the bytes do not read back as the message"
        return True, ""

    def _padding_mask(self) -> list[bool]:
        """True at the padding bytes of the buffer."""
        mask = [False] * len(self._buf)
        off = 4 + 8 + 4 + 1                                   # header, stamp, frame_id
        marks = []

        def pad(k, off):
            end = 4 + _align(off - 4, k)
            marks.extend(range(off, end))
            return end

        off = pad(4, off) + 4
        for name in self.names:
            off = pad(4, off)
            off += 4 + len(name.encode("utf-8")) + 1
        for _ in range(3):
            off = pad(4, off) + 4
            off = pad(8, off) + 8 * self.n
        for i in marks:
            mask[i] = True
        return mask


def parse_float64_multiarray(raw: bytes):
    """(data_offset, data as a float64 array) of a little-endian CDR
    ``std_msgs/Float64MultiArray``, or None when the bytes are not that simple form
    (another encoding, or malformed): the caller then deserializes them with rclpy,
    which reports what is wrong."""
    found = locate_float64_multiarray(raw)
    if found is None:
        return None
    data_offset, count, off = found
    return data_offset, np.frombuffer(raw, dtype="<f8", count=count, offset=off)


def header_stamp_ns(raw: bytes) -> int | None:
    """The ``header.stamp`` (ns) of a little-endian CDR message whose first field is a
    ``std_msgs/Header`` (``sensor_msgs/JointState``, ``diagnostic_msgs/DiagnosticArray``),
    or None for another encoding or too few bytes."""
    if len(raw) < 12 or raw[:2] != CDR_LE:
        return None
    sec, nsec = _STAMP.unpack_from(raw, 4)
    return sec * 1_000_000_000 + nsec


def float64_multiarray_stamp_ns(raw: bytes) -> int | None:
    """The sample stamp (ns) in ``data[0:2]`` of a stamped ``Float64MultiArray``
    (docs/INTERFACES.md), or None when the bytes are not one (see
    :func:`parse_float64_multiarray`)."""
    found = locate_float64_multiarray(raw)
    if found is None or found[0] != 2 or found[1] < 2:     # data_offset = messages.STAMP_WORDS
        return None
    sec, nsec = struct.unpack_from("<2d", raw, found[2])
    if not (0 <= sec < 2 ** 53 and 0 <= nsec < 1e9) or sec != int(sec) or nsec != int(nsec):
        return None
    return int(sec) * 1_000_000_000 + int(nsec)


def locate_float64_multiarray(raw: bytes):
    """(data_offset, number of data words, byte offset of the first) of a little-endian
    CDR ``std_msgs/Float64MultiArray``, or None (see :func:`parse_float64_multiarray`)."""
    try:
        if raw[:2] != CDR_LE:
            return None
        end = len(raw)
        off = 4
        (ndim,) = _U32.unpack_from(raw, off)
        off += 4
        if ndim > 64:
            return None
        for _ in range(ndim):
            off = 4 + _align(off - 4, 4)
            (slen,) = _U32.unpack_from(raw, off)
            off += 4 + slen                                # label (with its NUL)
            off = 4 + _align(off - 4, 4) + 8               # size, stride
        off = 4 + _align(off - 4, 4)
        data_offset, count = struct.unpack_from("<II", raw, off)
        off += 8
        if count:
            off = 4 + _align(off - 4, 8)
        if off + 8 * count > end:
            return None
        return data_offset, count, off
    except (struct.error, ValueError, IndexError):
        return None


def _layout_bytes(layout) -> bytes:
    """CDR of a ``std_msgs/MultiArrayLayout`` starting right after the 4-byte header."""
    body = bytearray()

    def pad(k):
        body.extend(b"\x00" * (_align(len(body), k) - len(body)))

    body += _U32.pack(len(layout.dim))
    for d in layout.dim:
        raw = d.label.encode("utf-8") + b"\x00"
        pad(4)
        body += _U32.pack(len(raw)) + raw
        pad(4)
        body += struct.pack("<II", d.size, d.stride)
    pad(4)
    body += _U32.pack(layout.data_offset)
    return bytes(body)


class Float64MultiArrayWriter:
    """Serialized ``std_msgs/Float64MultiArray`` of a fixed layout and data length.

    ``fill(values)`` writes the ``count`` doubles and returns the message as bytes, for
    ``publisher.publish(bytes)``.  Checked at construction against rclpy's own
    serialization; where it differs :attr:`usable` is False (publish objects instead)."""

    def __init__(self, layout, count: int):
        self.count = int(count)
        body = bytearray(_layout_bytes(layout))
        body += _U32.pack(self.count)
        if self.count:
            body.extend(b"\x00" * (_align(len(body), 8) - len(body)))
        self._off = 4 + len(body)
        body += b"\x00" * (8 * self.count)
        self._buf = bytearray(CDR_LE + b"\x00\x00" + bytes(body))
        self._pack = struct.Struct(f"<{self.count}d").pack_into
        self._layout = layout
        self.usable, self.why_not = self._check()

    def fill(self, values) -> bytes:
        self._pack(self._buf, self._off, *values)
        return bytes(self._buf)

    def _check(self) -> tuple[bool, str]:
        try:
            from rclpy.serialization import deserialize_message, serialize_message
            from std_msgs.msg import Float64MultiArray
        except ImportError as exc:  # pragma: no cover
            return False, f"rclpy not importable: {exc}"
        vals = (np.arange(self.count) * 0.37 - 1.5).tolist()
        mine = self.fill(vals)
        ref = Float64MultiArray()
        ref.layout = self._layout
        ref.data = vals
        try:
            theirs = serialize_message(ref)
            back = deserialize_message(mine, Float64MultiArray)
        except Exception as exc:  # noqa: BLE001
            return False, f"serialization check failed: {exc!r}"
        if len(theirs) != len(mine) or theirs[:4] != mine[:4]:
            return False, f"the middleware writes {len(theirs)} bytes with header {theirs[:4].hex()}"
        located = locate_float64_multiarray(theirs)
        if located is None or located[2] != self._off or theirs[self._off:] != mine[self._off:]:
            return False, "the middleware's serialization differs"
        if list(back.data) != vals or back.layout.data_offset != self._layout.data_offset:
            return False, "the bytes do not read back as the message"
        return True, ""


class JointStateReader:
    """Reads a serialized ``sensor_msgs/JointState`` with known joint names.

    ``read(raw)`` returns (stamp_ns, position, velocity, effort) as float arrays when
    the bytes are the little-endian form with exactly these names in this order and
    ``n`` values in each array, else None (the caller then deserializes with rclpy and
    checks it the slow way, which names any problem)."""

    def __init__(self, names):
        self.names = tuple(str(x) for x in names)
        self.n = n = len(self.names)
        w = JointStateWriter(self.names)       # the same byte layout as the bridge writes
        tpl = bytes(w._buf)
        self._size = len(tpl)
        self._offsets = op, ov, oe = w._offsets
        # the bytes that are the same in every such message: frame_id, names, counts, padding
        self._constant = [(a, b, tpl[a:b]) for a, b in ((12, op), (op + 8 * n, ov), (ov + 8 * n, oe))]
        self._dt = np.dtype("<f8")

    def read(self, raw):
        if len(raw) != self._size or raw[:2] != CDR_LE:
            return None
        for a, b, blob in self._constant:
            if raw[a:b] != blob:
                return None
        sec, nsec = _STAMP.unpack_from(raw, 4)
        op, ov, oe = self._offsets
        n = self.n
        dt = self._dt
        return (sec * 1_000_000_000 + nsec, np.frombuffer(raw, dt, n, op), np.frombuffer(raw, dt, n, ov),
                np.frombuffer(raw, dt, n, oe))
