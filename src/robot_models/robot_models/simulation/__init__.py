"""Simulation: the plant, the lab's signal chain and the compiled closed loop.

What is where:

* :mod:`.plant` - :class:`Plant` (the simulated robot, RK4 over the model's joint-space
  dynamics) and :class:`PlantError`;
* :mod:`.closed_loop` - :func:`run_closed_loop`, which simulates a controller tracking
  a trajectory and returns a :class:`RunRecord`;
* :mod:`.engine` - the compiled closed-loop engine :func:`run_closed_loop` runs;
* :mod:`.signal_chain` - the effort-to-DAC and encoder-to-joint arithmetic of the lab
  hardware, shared with ``hw_bridge``.
"""
from .closed_loop import RunRecord, run_closed_loop
from .plant import Plant, PlantError

__all__ = ["Plant", "PlantError", "RunRecord", "run_closed_loop"]
