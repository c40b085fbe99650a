"""Encoding and checking of the stack's messages (docs/INTERFACES.md).

Float64MultiArray convention: ``layout.data_offset = 2``, ``data[0:2]`` = the sample
stamp (sec, nanosec), then the payload, row-major, with labelled dimensions.
Decoders never raise on bad input from the network: they return ``None`` and a reason,
so a node can log it (throttled), count it and drop the message.
"""
from __future__ import annotations

import math
from array import array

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
        if len(data) != STAMP_WORDS + self.size:
            return None, None, f"wrong length {len(data)}, expected {STAMP_WORDS + self.size}"
        if msg.layout.data_offset != STAMP_WORDS:
            return None, None, f"layout.data_offset {msg.layout.data_offset}, expected {STAMP_WORDS}"
        arr = np.frombuffer(data, dtype=np.float64) if isinstance(data, array) else np.asarray(data, dtype=float)
        sec, nsec = arr[0], arr[1]
        if not (math.isfinite(sec) and math.isfinite(nsec)) or sec < 0 or not (0 <= nsec < 1e9) \
                or sec != int(sec) or nsec != int(nsec):
            return None, None, f"invalid stamp words ({sec!r}, {nsec!r})"
        payload = arr[STAMP_WORDS:].copy()          # writable: the compiled kernels want it so
        if not math.isfinite(float(payload @ payload)):
            return None, None, "payload contains NaN or Inf"
        return int(sec) * 1_000_000_000 + int(nsec), payload, ""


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
