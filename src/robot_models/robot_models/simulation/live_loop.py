"""The closed loop with changes of the law while it runs (:func:`run_with_changes`).

Step by step in Python, as the ROS stack runs in lockstep: the bridge's sim backend
(plant, encoder counts and filtered velocity of the lab signal chain, DAC and amplifier
arithmetic of the effort) and the controller node's law, a
:class:`robot_models.control.live.LiveLaw`; a change requested for sample k is swapped in
at the start of step k, as the node does at its next sample.  Without changes it is
:func:`robot_models.simulation.run_closed_loop` with the hardware effects and no delay,
sample for sample (tested), so a run with changes can be compared with the stack's.
"""
from __future__ import annotations

import numpy as np

from ..control.controllers import Reference
from ..control.live import LiveLaw
from .plant import Plant
from .signal_chain import EncoderDecoder, VelocityEstimator


def run_with_changes(desc, ctrl, traj, kw: dict, changes: dict) -> dict:
    """Simulate law ``ctrl`` on ``traj`` (``kw``: robot_models.simulate.build_run's, with
    the hardware effects and ``delay_samples`` 0); ``changes`` {sample k: (law name, gains)}
    swaps that law in at the start of step k.

    Returns arrays (N, n) ``tau_cmd``, ``tau_applied``, ``error`` (e = chi_d - chi), and
    ``switches`` {k: (old law's effort at that sample's state and reference, with its
    internal state as it was; the new law's, the one applied; that state; that reference)}."""
    model, chain = desc.model, desc.chain
    if kw.get("delay_samples", 0) != 0 or kw.get("chain") is None:
        raise ValueError("run_with_changes: the hardware effects without delay (the lockstep stack's loop)")
    dt = kw["dt"]
    plant = Plant(model, kw["q0"], coulomb_smoothing=kw["coulomb_smoothing"], substeps=kw["substeps"])
    dec = EncoderDecoder(chain, model.home())
    vel = VelocityEstimator(model.n, dt, kw["velocity_filter_hz"])
    live = LiveLaw(ctrl, ctrl.effort_limit)
    ctrl.reset()
    steps = int(round(kw["duration"] / dt))
    rec = {k: np.zeros((steps + 1, model.n)) for k in ("tau_cmd", "tau_applied", "error")}
    switches = {}
    for k in range(steps + 1):
        q = dec.update(chain.joint_to_counts(plant.q, model.home()))
        qd = vel.update(q)
        st = model.state_from_joints(q, qd)
        ref = Reference.from_buffer(traj.sample_flat(k * dt))
        if k in changes:
            name, gains = changes[k]
            live.request(live.prepare(name, gains), f"{name} at sample {k}")
            old = live.ctrl
            adapt, old.adapt = old.adapt, False      # what it would give here, its state untouched
            before = old.compute(st, ref, dt)
            old.adapt = adapt
            live.swap()
        out = live.ctrl.compute(st, ref, dt)
        if not out.ok:
            raise RuntimeError(f"sample {k}: the law refused: {out.reason}")
        if k in changes:
            switches[k] = (before.tau.copy(), out.tau.copy(), st, Reference(*np.split(ref.buf.copy(), 3)))
        codes, _ = chain.command_effort(out.tau)
        applied, _ = chain.dac_to_effort(codes)
        rec["tau_cmd"][k] = out.tau
        rec["tau_applied"][k] = applied
        rec["error"][k] = out.error
        if k < steps:
            plant.step(applied, dt)
    rec["switches"] = switches
    return rec
