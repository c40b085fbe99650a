"""The in-process CAN link of ``backend:=sim``: the emulated DAQ answers in the sender's thread.

Why (docs/PROTOCOL.md, "Performance of the realtime mode"): on this project's 2-core machines a Python call costs 5-10x
more right after a 1 ms sleep than in a tight loop, and every thread hand-off is such
a wake-up.  Over python-can's ``virtual`` bus, with the emulator on its own thread,
each sample woke three threads in turn (the bridge's loop sends SYNC, the emulator
answers, the loop wakes again for the feedback; a command wakes the emulator once
more), and each frame was deep-copied into a locked queue.

A :class:`SimLink` joins exactly two ends, each a python-can bus (:class:`SimLinkBus`,
wrapped in a :class:`~hw_bridge.transport.Transport` as any other bus):

* what the **DAQ end** sends is queued for the bridge end (``queue.SimpleQueue``; the
  bridge's ``recv(timeout)`` blocks on it as on any bus);
* what the **bridge end** sends goes to the handler given to :meth:`SimLink.serve`
  (the emulator's ``EmulatedDevice.handle``), called in the sending thread before
  ``send`` returns: a DAQ that answers in zero time.  SYNC(k) returns with the
  feedback of sample k already queued, and a command set is latched at the instant it
  is sent, which is when the bridge's thread sent it.

The frames are the ``can.Message`` objects of the protocol, built and decoded by the
same code as on a real bus; the emulator is the same object with the same handlers.
Only the hand-off differs.  Messages are passed on, not copied: every sender in this
package builds a fresh message for each frame and never touches it after ``send``
(python-can's ``virtual`` bus copies because its senders may reuse messages).

Without a handler the frames for the DAQ are queued on the DAQ end, whose ``recv``
returns them, so an emulator may also serve the link from a thread of its own
(``EmulatedDevice.start``).  :meth:`SimLink.open_node` adds a third node to the bus: it
receives every frame that the others send, and what it sends reaches both (tests use
it as a sniffer, or to put frames on the bus that nobody should send).  ``echo=True``
makes the link hand every sender its own frames back, as ``udp_multicast`` does (not
to a DAQ served inline, whose frames are sent from inside its handler); tests use it
to put an echoing bus under a flood without python-can's copy of every frame.

A real bus, or ``sim_device`` as its own process, uses python-can's interfaces
(``backend:=hardware``); this link exists only inside one process.
"""
from __future__ import annotations

import itertools
import queue
import time

import can

BRIDGE_END = "bridge"
DAQ_END = "daq"

_LINKS = itertools.count()


class SimLinkBus(can.BusABC):
    """One end of a :class:`SimLink` (a python-can bus)."""

    def __init__(self, link: "SimLink", end: str, inbox: queue.SimpleQueue, **kwargs):
        self._link = link
        self.end = end
        self._inbox = inbox
        self.channel_info = f"simlink {link.name} ({end} end)"
        super().__init__(channel=f"{link.name}:{end}", **kwargs)

    @property
    def echoes_own_frames(self) -> bool:
        """Read by hw_bridge.transport: does this bus hand its own frames back?"""
        return self._link.echo

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._is_shutdown:
            raise can.CanOperationError(f"{self.channel_info}: shut down")
        msg.timestamp = time.time()
        self._link._deliver(self, msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self._filters is not None:
            return super().recv(timeout)
        return self._get(timeout)

    def _recv_internal(self, timeout):
        return self._get(timeout), False

    def _get(self, timeout):
        try:
            if timeout is not None and timeout <= 0:
                return self._inbox.get_nowait()
            return self._inbox.get(True, timeout)
        except queue.Empty:
            return None

    def shutdown(self) -> None:
        super().shutdown()
        self._link._closed(self)


class SimLink:
    """An in-process link between the bridge and the emulated DAQ (see the module docstring).

    ``bridge_bus`` and ``daq_bus`` are its two ends; :meth:`serve` attaches the DAQ's
    frame handler.  ``fd`` is accepted for symmetry with real buses: the link carries
    classic and FD frames alike."""

    def __init__(self, name: str | None = None, fd: bool = False, echo: bool = False):
        self.name = name or f"simlink-{next(_LINKS)}"
        self.fd = bool(fd)
        self.echo = bool(echo)
        self._handler = None
        self._daq_open = True
        self._others: tuple[SimLinkBus, ...] = ()
        self.bridge_bus = SimLinkBus(self, BRIDGE_END, queue.SimpleQueue())
        self.daq_bus = SimLinkBus(self, DAQ_END, queue.SimpleQueue())

    def serve(self, handler) -> None:
        """Call ``handler(msg)`` in the sending thread for every frame sent to the DAQ
        end (``None``: queue them on the DAQ end again).  The handler must not raise."""
        self._handler = handler

    def open_node(self) -> SimLinkBus:
        """Another node on the bus: it receives every frame sent from now on by the
        bridge end and the DAQ end, and what it sends reaches both."""
        bus = SimLinkBus(self, "node", queue.SimpleQueue())
        self._others = self._others + (bus,)
        return bus

    def _deliver(self, sender: SimLinkBus, msg: can.Message) -> None:
        if self.echo and (sender is not self.daq_bus or self._handler is None):
            sender._inbox.put(msg)
        for bus in self._others:
            if bus is not sender:
                bus._inbox.put(msg)
        if sender is not self.bridge_bus:
            self.bridge_bus._inbox.put(msg)
        if sender is not self.daq_bus:
            handler = self._handler
            if handler is not None:
                handler(msg)
            elif self._daq_open:
                self.daq_bus._inbox.put(msg)
            # else: nobody is on the DAQ end any more; the frame is lost, as on a bus
            # whose other node is switched off

    def _closed(self, bus: SimLinkBus) -> None:
        if bus is self.daq_bus:
            self._daq_open = False
            self._handler = None
        elif bus in self._others:
            self._others = tuple(b for b in self._others if b is not bus)
