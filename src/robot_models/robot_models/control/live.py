"""A law that can change while it runs: new gains or another law, swapped in between two
control steps (:class:`LiveLaw`).

A change is built and validated as a whole before it is accepted (:meth:`LiveLaw.prepare`:
the new controller object, exactly as at start-up; an error is a ConfigError and nothing
changes), then waits (:meth:`LiveLaw.request`) until the caller's next sample boundary
(:meth:`LiveLaw.swap`, called by whoever runs the steps, before a step and never inside
one).  What the new law starts with:

* **another law** (a switch): its initial internal state, as after ``reset()``: PID's
  integral at zero, the adaptive estimate at its ``theta0`` (the robot description's
  theta, or ``gains.theta0``), also when switching back to a law used before.  So the
  effort of the switch sample is the new law's at the measured state, and the jump from
  what the old law would have given there is exactly the difference of the two laws at
  that state, nothing from a stale integral or estimate;
* **the same law with new gains** (or with the effort saturation switched on or off):
  its internal state goes on (PID's integral clamped to
  the new ``integral_limit``, the estimate projected onto the new ``theta_min`` /
  ``theta_max`` box), except that a new ``theta0`` restarts the estimate from it; the
  effort then changes by the new gains times the same errors and state, no more.

The ``adapt`` flag (the node freezes the internal state while the bridge does not apply
its commands) goes over to the new law.
"""
from __future__ import annotations

import numpy as np

from .controllers import PoseController, make_controller


#: :meth:`LiveLaw.prepare`'s default: the effort limit in use
KEEP = object()


class LiveLaw:
    """The law in use (:attr:`ctrl`) and the change waiting for the next sample."""

    def __init__(self, ctrl: PoseController, effort_limit=None):
        self.ctrl = ctrl
        self.effort_limit = effort_limit
        self.pending: PoseController | None = None
        self.pending_what: list[str] = []     # what each accepted change was, for the log

    def prepare(self, name: str, gains: dict, effort_limit=KEEP) -> PoseController:
        """The law ``name`` with ``gains`` (and ``effort_limit``: the saturation, None for
        none; by default the one in use), validated as at start-up (ConfigError otherwise);
        nothing changes here."""
        limit = self.effort_limit if effort_limit is KEEP else effort_limit
        return make_controller(name, self.ctrl.model, gains, limit)

    def request(self, new: PoseController, what: str) -> None:
        """``new`` replaces the law at the next :meth:`swap`.  A later request before that
        swap replaces it (it was prepared from the state after this one); both are
        reported by the swap."""
        self.pending = new
        self.pending_what.append(what)

    def swap(self):
        """At a sample boundary: the pending law, if any, takes over with the internal state
        of the module docstring.  Returns (old law, what changed: list) or None."""
        new = self.pending
        if new is None:
            return None
        old, what = self.ctrl, self.pending_what
        self.pending, self.pending_what = None, []
        carry_state(old, new)
        self.ctrl = new
        self.effort_limit = new.effort_limit
        return old, what


def carry_state(old: PoseController, new: PoseController) -> None:
    """Set ``new``'s internal state from ``old``'s (module docstring)."""
    new.reset()
    new.adapt = old.adapt
    if new.name != old.name:
        return
    np.clip(old.z, -new.zlim, new.zlim, out=new.z)
    if np.array_equal(new.theta0, old.theta0):
        np.clip(old.theta, new.th_min, new.th_max, out=new.theta)
