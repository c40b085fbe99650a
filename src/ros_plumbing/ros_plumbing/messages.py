"""Encoding and checking of the stack's messages (docs/INTERFACES.md).

Float64MultiArray convention: ``layout.data_offset = 2``, ``data[0:2]`` = the sample
stamp (sec, nanosec), then the payload, row-major, with labelled dimensions.
Decoders never raise on bad input from the network: they return ``None`` and a reason,
so a node can log it (throttled), count it and drop the message.
"""
from __future__ import annotations

import math
from array import array
from typing import NamedTuple

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

STAMP_WORDS = 2


def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


class ArrayCodec:
    """A fixed Float64MultiArray layout: ``quantities`` x ``axes`` after the stamp.

    ``quantities``: list of (name, unit) pairs; ``axes``: axis names.  With one
    quantity the layout has a single dimension labelled ``"name[unit]: a1, a2"``.
    """

    def __init__(self, quantities: list[tuple[str, str]], axes: list[str], flat_title: str | None = None):
        self.quantities = list(quantities)
        self.axes = list(axes)
        self.n = len(axes)
        self.size = len(quantities) * self.n
        axis_label = ", ".join(axes)
        if flat_title is not None:
            # one dimension listing every element, for payloads that are not a grid
            dims = [MultiArrayDimension(label=f"{flat_title}: {axis_label}", size=self.n, stride=self.n)]
            self.size = self.n
        elif len(quantities) == 1:
            name, unit = quantities[0]
            dims = [MultiArrayDimension(label=f"{name}[{unit}]: {axis_label}", size=self.n, stride=self.n)]
        else:
            qlabel = ", ".join(f"{q}[{u}]" for q, u in quantities)
            dims = [MultiArrayDimension(label=f"quantity: {qlabel}", size=len(quantities), stride=self.size),
                    MultiArrayDimension(label=f"axis: {axis_label}", size=self.n, stride=self.n)]
        self.layout = MultiArrayLayout(dim=dims, data_offset=STAMP_WORDS)
        self._buf = np.zeros(STAMP_WORDS + self.size)

    def serialized(self, stamp_ns: int, payload) -> bytes | Float64MultiArray:
        """The message as CDR bytes (``publisher.publish`` sends them as they are) or, where
        the middleware's encoding is not the one :mod:`ros_plumbing.cdr` writes, as an
        object.  At 1 kHz on this project's machines the bytes cost about half."""
        w = self.__dict__.get("_writer")
        if w is None:
            from .cdr import Float64MultiArrayWriter
            w = self._writer = Float64MultiArrayWriter(self.layout, STAMP_WORDS + self.size)
        if not w.usable:
            return self.encode_reused(stamp_ns, payload)
        buf = self._buf
        buf[0] = stamp_ns // 1_000_000_000
        buf[1] = stamp_ns % 1_000_000_000
        buf[STAMP_WORDS:] = payload
        return w.fill(buf.tolist())

    def decode_raw(self, raw: bytes) -> tuple[int | None, np.ndarray | None, str]:
        """:meth:`decode` of a serialized message (a ``raw=True`` subscription)."""
        from .cdr import parse_float64_multiarray
        parsed = parse_float64_multiarray(raw)
        if parsed is None:
            from rclpy.serialization import deserialize_message
            try:
                return self.decode(deserialize_message(raw, Float64MultiArray))
            except Exception as exc:  # noqa: BLE001 - anything malformed is a rejection
                return None, None, Rejection("layout", f"not a Float64MultiArray: {exc}")
        data_offset, data = parsed
        return self._check(data_offset, data)

    def encode(self, stamp_ns: int, payload: np.ndarray) -> Float64MultiArray:
        """A new message (safe to keep, e.g. to re-send it)."""
        msg = Float64MultiArray()
        msg.layout = self.layout
        msg.data = self._data(stamp_ns, payload)
        return msg

    def encode_reused(self, stamp_ns: int, payload: np.ndarray) -> Float64MultiArray:
        """The codec's own message object, refilled: for publishing right away (rclpy
        serialises on publish); much cheaper at 1 kHz than building a message."""
        msg = self.__dict__.get("_msg")
        if msg is None:
            msg = self._msg = Float64MultiArray()
            msg.layout = self.layout
        msg.data = self._data(stamp_ns, payload)
        return msg

    def _data(self, stamp_ns, payload):
        buf = self._buf
        buf[0] = stamp_ns // 1_000_000_000
        buf[1] = stamp_ns % 1_000_000_000
        buf[STAMP_WORDS:] = payload
        return array("d", buf.tobytes())

    def decode(self, msg: Float64MultiArray) -> tuple[int | None, np.ndarray | None, str]:
        """(stamp_ns, payload (size,), "") or (None, None, reason)."""
        data = msg.data
        arr = np.frombuffer(data, dtype=np.float64) if isinstance(data, array) else np.asarray(data, dtype=float)
        return self._check(msg.layout.data_offset, arr)

    def _check(self, data_offset, arr) -> tuple[int | None, np.ndarray | None, str]:
        why = check_words(data_offset, arr.shape[0], STAMP_WORDS + self.size)
        if why is None:
            why = check_stamp(arr[0], arr[1])
        if why is not None:
            return None, None, why
        payload = arr[STAMP_WORDS:].copy()          # writable: the compiled kernels want it so
        if not math.isfinite(float(payload @ payload)):
            return None, None, Rejection("nonfinite", "payload contains NaN or Inf")
        return int(arr[0]) * 1_000_000_000 + int(arr[1]), payload, ""


class Rejection(NamedTuple):
    """Why a stamped Float64MultiArray was refused: ``kind`` is the counter it is
    counted under (length, layout, stamp, nonfinite), ``text`` the message to log."""
    kind: str
    text: str

    def __str__(self) -> str:
        return self.text


def check_words(data_offset, count: int, expected: int) -> Rejection | None:
    """The layout of a stamped array: ``expected`` words in all, payload after the stamp."""
    if count != expected:
        return Rejection("length", f"wrong length {count}, expected {expected}")
    if data_offset != STAMP_WORDS:
        return Rejection("layout", f"layout.data_offset {data_offset}, expected {STAMP_WORDS}")
    return None


def check_stamp(sec: float, nsec: float) -> Rejection | None:
    """The stamp words (sec, nanosec) of a stamped array: whole, finite, in range."""
    if not (math.isfinite(sec) and math.isfinite(nsec)) or sec < 0 or not (0 <= nsec < 1e9) \
            or sec != int(sec) or nsec != int(nsec):
        return Rejection("stamp", f"invalid stamp words ({sec!r}, {nsec!r})")
    return None


def effort_codec(joint_names, effort_units) -> ArrayCodec:
    unit = effort_units[0] if len(set(effort_units)) == 1 else "/".join(effort_units)
    return ArrayCodec([("effort", unit)], list(joint_names))


def desired_codec(pose_names, pose_units) -> ArrayCodec:
    u = _common_unit(pose_units)
    return ArrayCodec([("chi_d", u), ("chi_dot_d", f"{u}/s"), ("chi_ddot_d", f"{u}/s^2")], list(pose_names))


def flat_codec(title: str, labels) -> ArrayCodec:
    """A single labelled dimension listing every element, e.g. ``"pose: x[m], ..."``."""
    return ArrayCodec([], list(labels), flat_title=title)


def pose_codec(model) -> ArrayCodec:
    """``pose``: chi (n), chi_dot (n), rho (m), rho_dot (m) of the sample (docs/INTERFACES.md).

    rho_dot's first n entries are the measured q_dot, so the controller evaluates the
    model from exactly the velocity the bridge measured."""
    labels = [f"{p}[{u}]" for p, u in zip(model.pose_names, model.pose_units)]
    labels += [f"{p}_dot[{u}/s]" for p, u in zip(model.pose_names, model.pose_units)]
    units = list(model.joint_units) + ["rad"] * len(model.passive_names)
    names = list(model.joint_names) + list(model.passive_names)
    labels += [f"{j}[{u}]" for j, u in zip(names, units)]
    labels += [f"{j}_dot[{u}/s]" for j, u in zip(names, units)]
    return flat_codec("chi, chi_dot, rho, rho_dot", labels)


def controller_state_codec(model, internal_names) -> ArrayCodec:
    """``controller_state``: e, e_dot, tau, chi, chi_d, then the law's internal state."""
    pn, pu = model.pose_names, model.pose_units
    labels = [f"e_{p}[{u}]" for p, u in zip(pn, pu)] + [f"e_dot_{p}[{u}/s]" for p, u in zip(pn, pu)]
    labels += [f"tau_{j}[{u}]" for j, u in zip(model.joint_names, model.effort_units)]
    labels += [f"{p}[{u}]" for p, u in zip(pn, pu)] + [f"{p}_d[{u}]" for p, u in zip(pn, pu)]
    labels += list(internal_names)
    return flat_codec("controller state", labels)


def _common_unit(units) -> str:
    return units[0] if len(set(units)) == 1 else "m|rad"


def joint_state(stamp_ns: int, names, position, velocity, effort, msg: JointState | None = None) -> JointState:
    """A JointState; pass ``msg`` to refill an existing one (cheaper at 1 kHz)."""
    if msg is None:
        msg = JointState()
        msg.name = list(names)
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.position = array("d", np.asarray(position, dtype=np.float64).tobytes())
    msg.velocity = array("d", np.asarray(velocity, dtype=np.float64).tobytes())
    msg.effort = array("d", np.asarray(effort, dtype=np.float64).tobytes())
    return msg


def _as_array(values) -> np.ndarray:
    if isinstance(values, array):
        return np.frombuffer(values, dtype=np.float64)
    return np.asarray(values, dtype=float)


class JointStateInput:
    """Decodes ``joint_states`` received as bytes (a ``raw=True`` subscription).

    The bridge's messages (these names, in order, n values each) are read in place
    (:class:`ros_plumbing.cdr.JointStateReader`); anything else is deserialized and
    checked by :func:`check_joint_state`.  ``read(raw)`` -> (stamp_ns, q, q_dot, "") or
    (None, None, None, reason)."""

    def __init__(self, names):
        from .cdr import JointStateReader
        self.names = list(names)
        self.reader = JointStateReader(names)

    def read(self, raw):
        got = self.reader.read(raw)
        if got is not None:
            stamp, pos, vel, _ = got
            if math.isfinite(float(pos @ pos + vel @ vel)):
                return stamp, pos.copy(), vel.copy(), ""
            return None, None, None, "position or velocity contains NaN or Inf"
        from rclpy.serialization import deserialize_message
        try:
            msg = deserialize_message(raw, JointState)
        except Exception as exc:  # noqa: BLE001
            return None, None, None, f"not a JointState: {exc}"
        pos, vel, why = check_joint_state(msg, self.names)
        if pos is None:
            return None, None, None, why
        return stamp_to_ns(msg.header.stamp), pos, vel, ""


def check_joint_state(msg: JointState, names) -> tuple[np.ndarray | None, np.ndarray | None, str]:
    """(position, velocity, "") for a well-formed JointState of these joints, in that order."""
    n = len(names)
    if msg.name != names and list(msg.name) != list(names):
        if sorted(msg.name) != sorted(names):
            return None, None, f"joint names {list(msg.name)} do not match {list(names)}"
        order = [list(msg.name).index(j) for j in names]
    else:
        order = None
    if len(msg.position) != n or len(msg.velocity) != n:
        return None, None, f"position/velocity lengths {len(msg.position)}/{len(msg.velocity)}, expected {n}"
    pos = _as_array(msg.position)
    vel = _as_array(msg.velocity)
    if order is not None:
        pos, vel = pos[order], vel[order]
    if not math.isfinite(float(pos @ pos + vel @ vel)):
        return None, None, "position or velocity contains NaN or Inf"
    return pos.copy(), vel.copy(), ""
