"""Fixtures of the hw_bridge tests: robots, virtual CAN channels, bridge/DAQ pairs.

Every test gets its own virtual channel (python-can's virtual interface is
in-process: channels are a module-level dict), so tests never see each other's
frames.
"""
from __future__ import annotations

import itertools
import os

import pytest

from robot_models.description import load_description

from hw_bridge.bridge import BridgeConfig, BridgeCore
from hw_bridge.device import device_from_description
from hw_bridge.testing import FakeClock, six_axis_device
from hw_bridge.simlink import SimLink
from hw_bridge.transport import Transport, open_bus

_channels = itertools.count()
SLOW_DAQ = {"watchdog_timeout": 30.0}


@pytest.fixture(scope="session")
def fivebar():
    return load_description("fivebar")


@pytest.fixture(scope="session")
def hexapod():
    return load_description("hexapod")


@pytest.fixture
def channel():
    return f"test-{os.getpid()}-{next(_channels)}"


@pytest.fixture
def make_pair(channel, fivebar, hexapod):
    """Factory: (core, device, sniffer) on one virtual channel; all shut down afterwards.

    ``robot='fivebar'`` or ``'hexapod'`` uses the real description (Plant with friction);
    ``robot=6`` the 6-axis stand-in.  Keyword arguments go to BridgeConfig (``device_kw`` to the
    device); ``start=False`` leaves starting to the test."""
    made = []

    def factory(robot="fivebar", start=True, run_loop=True, clock_ns=None, on_sample=None,
                device_kw=None, stamp0_ns=0, link="virtual", echo=False, **cfg_kw):
        """``link``: "virtual" (python-can's bus, the DAQ on its own thread) or "inline"
        (hw_bridge.simlink, the DAQ answering in the sender's thread, as backend:=sim).
        ``echo`` (virtual): the bridge's and the DAQ's buses hand them their own frames
        back, as udp_multicast does."""
        device_kw = dict(device_kw or {})
        fd = cfg_kw.get("fd", False)
        own = {"receive_own_messages": True} if echo else {}
        if link == "inline":
            sim = SimLink(channel, fd)
            dev_bus = Transport(sim.daq_bus, fd=fd)
        else:
            dev_bus = open_bus("virtual", channel, fd=fd, options=own)
        if robot in ("fivebar", "hexapod"):
            desc = fivebar if robot == "fivebar" else hexapod
            dev = device_from_description(desc, dev_bus, fd=fd, **device_kw)
            chain, home, names = desc.chain, desc.model.home(), desc.model.joint_names
            cfg_kw.setdefault("velocity_filter_hz", desc.velocity_filter_hz)
        else:
            dev, chain, home = six_axis_device(dev_bus, fd=fd, **device_kw)
            names = tuple(f"q{i + 1}" for i in range(6))
        cfg = BridgeConfig(chain=chain, home=home, joint_names=names, **cfg_kw)
        if link == "inline":
            sniffer = Transport(sim.open_node(), fd=fd)
            bus = Transport(sim.bridge_bus, fd=fd)
        else:
            sniffer = open_bus("virtual", channel, fd=fd)
            bus = open_bus("virtual", channel, fd=fd, options=own)
        kwargs = {} if clock_ns is None else {"clock_ns": clock_ns}
        core = BridgeCore(cfg, bus, on_sample=on_sample, stamp0_ns=stamp0_ns, **kwargs)
        if link == "inline":
            dev.serve_inline(sim)
        else:
            dev.start()
        made.append((core, dev, sniffer))
        if start:
            core.start(run_loop=run_loop)
        return core, dev, sniffer

    yield factory
    for core, dev, sniffer in made:
        core.shutdown()
        dev.stop()
        sniffer.shutdown()


@pytest.fixture
def rt(make_pair):
    """A realtime 6-axis core driven by hand: returns (core, dev, sniffer, clock, step).

    The emulated DAQ answers from its own thread; its watchdog is set long so that a
    slow test machine cannot trip it (the watchdog has its own tests in test_device.py)."""
    def build(**kw):
        clock = FakeClock()
        kw.setdefault("auto_enable", True)
        kw.setdefault("feedback_timeout", 1.0)          # real seconds: the fake clock does not move
        core, dev, sniffer = make_pair(robot=6, run_loop=False, clock_ns=clock, device_kw=SLOW_DAQ, **kw)
        state = {"k": 0}

        def step(n=1):
            last = None
            for _ in range(n):
                last, _ = core.cycle(state["k"], clock())
                state["k"] += 1
                clock.advance(1e-3)
            return last

        return core, dev, sniffer, clock, step
    return build
