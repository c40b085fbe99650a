"""What a node knows about its inputs: how old each one is, and the bridge's state.

* :class:`InputWatch` - one input (a topic): when it was last received.  It is
  ``waiting`` until the first message, ``fresh``, or ``stale`` once nothing came for
  ``input_timeout``.  :meth:`InputWatch.check` (from a node's timer) logs each change
  once - stale, and received again with how long it was away - never per sample.
* :class:`BridgeLink` - the ``bridge_state`` subscription (``ros_plumbing.bridge_state``):
  the latest state, its freshness, and whether the bridge applies the commands of a
  given sample (:meth:`BridgeLink.engaged`).
* :func:`summary` - the worst level, a message naming every input that is not fresh
  (with its age in ms) and an ``<input>_age_ms`` value per input, for /diagnostics;
  :func:`with_inputs` folds it into a node's own level and message; :func:`check_all`
  is the body of the node's 0.1 s timer (True: publish the diagnostics now).

``seen()`` costs one clock read: it is called for every message of a 1 kHz stream.
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticStatus

from . import bridge_state
from . import diagnostics as diag

WAITING, FRESH, STALE = "waiting", "fresh", "stale"


class InputWatch:
    """When one input was last received (see the module docstring)."""

    def __init__(self, name: str, timeout_s: float, logger, clock=time.monotonic_ns):
        self.name = name
        self.timeout_ns = int(timeout_s * 1e9)
        self.logger = logger
        self.clock = clock
        self.created_ns = clock()
        self.last_ns: int | None = None
        self.reported = WAITING
        self.stale_since_ns = 0

    def seen(self) -> None:
        self.last_ns = self.clock()

    def age_ms(self, now_ns: int | None = None) -> float | None:
        if self.last_ns is None:
            return None
        return ((self.clock() if now_ns is None else now_ns) - self.last_ns) / 1e6

    def state(self, now_ns: int | None = None) -> str:
        if self.last_ns is None:
            return WAITING
        now = self.clock() if now_ns is None else now_ns
        return STALE if now - self.last_ns > self.timeout_ns else FRESH

    def fresh(self, now_ns: int | None = None) -> bool:
        return self.state(now_ns) == FRESH

    def check(self, now_ns: int | None = None) -> bool:
        """Log a change of state once; True when the state changed."""
        now = self.clock() if now_ns is None else now_ns
        st = self.state(now)
        if st == self.reported:
            return False
        if st == STALE:
            self.stale_since_ns = self.last_ns
            self.logger.error(f"{self.name}: stale, nothing received for {self.age_ms(now):.0f} ms")
        elif st == FRESH and self.reported == STALE:
            self.logger.info(f"{self.name}: received again after {(self.last_ns - self.stale_since_ns) / 1e6:.0f} ms")
        self.reported = st
        return True

    def status(self, now_ns: int | None = None) -> tuple[int, str]:
        """(diagnostic level, text); text is '' when fresh."""
        now = self.clock() if now_ns is None else now_ns
        st = self.state(now)
        if st == WAITING:
            return diag.WARN, f"{self.name}: none received yet ({(now - self.created_ns) / 1e6:.0f} ms)"
        if st == STALE:
            return diag.ERROR, f"{self.name}: stale, last received {self.age_ms(now):.0f} ms ago"
        return diag.OK, ""


def summary(watches, now_ns: int | None = None) -> tuple[int, str, dict]:
    """(worst level, '; '-joined texts of the inputs that are not fresh, {name_age_ms: ...})."""
    level, texts, values = diag.OK, [], {}
    for w in watches:
        now = w.clock() if now_ns is None else now_ns
        lv, text = w.status(now)
        if text:
            texts.append(text)
        level = max(level, lv)
        age = w.age_ms(now)
        values[f"{w.name}_age_ms"] = "none" if age is None else round(age, 1)
    return level, "; ".join(texts), values


def with_inputs(level: int, message: str, watches) -> tuple[int, str, dict]:
    """A node's (level, message) made worse by its inputs'; plus the age values."""
    in_level, in_msg, values = summary(watches)
    if in_level > diag.OK:
        level = max(level, in_level)
        message = in_msg if message in ("", "ok") else f"{in_msg}; {message}"
    return level, message, values


def check_all(watches) -> bool:
    """:meth:`InputWatch.check` of each (each logs its own change); True if any changed."""
    changed = False
    for w in watches:
        changed |= w.check()
    return changed


class BridgeLink:
    """The bridge's state as this node sees it: the latest ``bridge_state`` and its age.

    ``on_change(previous, current)`` is called (in the executor) when the state, the
    epoch or ``applying`` changed, and for the first message."""

    def __init__(self, node, timeout_s: float, on_change=None):
        self.watch = InputWatch(bridge_state.TOPIC, timeout_s, node.get_logger())
        self.state: bridge_state.BridgeState | None = None
        self.on_change = on_change
        self.rejected = 0
        self._node = node
        node.create_subscription(DiagnosticStatus, bridge_state.TOPIC, self._on_msg, bridge_state.qos())

    def _on_msg(self, msg) -> None:
        s, why = bridge_state.decode(msg)
        if s is None:
            self.rejected += 1
            self._node.get_logger().warning(why, throttle_duration_sec=2.0)
            return
        self.watch.seen()
        prev, self.state = self.state, s
        if self.on_change is not None and (prev is None or (prev.state, prev.epoch, prev.applying)
                                           != (s.state, s.epoch, s.applying)):
            self.on_change(prev, s)

    @property
    def monotonic_offset_ns(self) -> int:
        """The bridge's stamp minus deadline on CLOCK_MONOTONIC (0: none; stats.SampleAges)."""
        s = self.state
        return 0 if s is None else s.monotonic_offset_ns

    def fresh(self, now_ns: int | None = None) -> bool:
        return self.state is not None and self.watch.fresh(now_ns)

    def engaged(self, stamp_ns: int, now_ns: int | None = None) -> tuple[bool, str]:
        """Whether the bridge applies a command computed from the sample stamped
        ``stamp_ns``: it is enabled, that sample is of the current enable, and its state
        is fresh; else (False, why).  (In realtime an enabled bridge that gets no fresh
        command leaves ``enabled`` within command_timeout.)"""
        s = self.state
        if s is None:
            return False, "no bridge_state received yet"
        if not self.watch.fresh(now_ns):
            return False, f"bridge_state stale ({self.watch.age_ms(now_ns):.0f} ms old)"
        if s.state != "enabled":
            return False, f"bridge {s.state}: {s.reason}"
        if stamp_ns < s.accept_from_ns:
            return False, "bridge enabled after this sample"
        return True, ""
