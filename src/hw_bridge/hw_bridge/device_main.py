"""The emulated DAQ + amplifiers + robot as its own process on a named CAN interface.

    ros2 run hw_bridge sim_device --robot fivebar --interface socketcan --channel vcan0
    python -m hw_bridge.device_main --robot fivebar --interface socketcan --channel vcan0

so that a lab can test the real bridge (``backend:=hardware can.channel:=vcan0``)
against it, or another CAN tool against the protocol.  No ROS is involved.  It
serves until SIGINT/SIGTERM (or ``--duration``), then closes the bus and exits 0;
a bad argument or an interface that cannot be opened exits 2 with a message.
"""
from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

import numpy as np

from robot_models.base import ConfigError
from robot_models.description import load_description

from ros_plumbing.rt import freeze_start_up_objects

from .device import DEFAULT_PEAK_TIME, DEFAULT_WATCHDOG, device_from_description
from .protocol import ProtocolError
from .transport import TransportError, open_bus, parse_options


def build_parser(default_robot: str = "fivebar") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sim_device", description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", default=default_robot, help="robot description (name or YAML path)")
    p.add_argument("--interface", default="socketcan", help="python-can interface (socketcan, virtual, ...)")
    p.add_argument("--channel", default="vcan0", help="CAN channel")
    p.add_argument("--bitrate", type=int, default=1_000_000, help="nominal bit rate [bit/s]")
    p.add_argument("--fd", action="store_true", help="open the bus in CAN FD mode")
    p.add_argument("--data-bitrate", type=int, default=2_000_000, help="CAN FD data bit rate [bit/s]")
    p.add_argument("--options", default="", help="extra python-can arguments, key=value,key=value")
    p.add_argument("--watchdog", type=float, default=DEFAULT_WATCHDOG,
                   help="outputs to 0 V after this long without a command set [s]")
    p.add_argument("--peak-time", type=float, default=DEFAULT_PEAK_TIME,
                   help="seconds at peak current before the I^2 t fold-back (0: none)")
    p.add_argument("--initial-q", type=float, nargs="*", default=None, help="initial joint position")
    p.add_argument("--no-holding-brake", action="store_true",
                   help="do not hold the robot at rest until the first command after enable")
    p.add_argument("--realtime-priority", type=int, default=50,
                   help="SCHED_FIFO priority of the serving thread, as the bridge's loop (0: normal scheduling); "
                        "the DAQ must answer each SYNC within the period, which a normal process on a busy PC "
                        "does not; needs root or CAP_SYS_NICE, else a warning and normal scheduling")
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0: run until signalled)")
    p.add_argument("--log-level", default="INFO")
    return p


def main(argv=None, default_robot: str = "fivebar") -> int:
    args = build_parser(default_robot).parse_args(argv)
    logging.basicConfig(level=getattr(logging, str(args.log_level).upper(), logging.INFO),
                        format="[sim_device] %(levelname)s %(message)s")
    log = logging.getLogger("sim_device")
    if not (args.watchdog > 0):
        print("sim_device: --watchdog must be > 0", file=sys.stderr)
        return 2
    if not 0 <= args.realtime_priority <= 99:
        print("sim_device: --realtime-priority must be in [0, 99]", file=sys.stderr)
        return 2
    try:
        desc = load_description(args.robot)
        q0 = None if args.initial_q is None else np.asarray(args.initial_q, dtype=float)
        if q0 is not None and q0.shape != (desc.model.n,):
            raise ConfigError(f"--initial-q: expected {desc.model.n} values, got {q0.size}")
        options = parse_options(args.options)
    except (ConfigError, ValueError, OSError) as exc:
        print(f"sim_device: {exc}", file=sys.stderr)
        return 2
    try:
        transport = open_bus(args.interface, args.channel, args.bitrate, args.fd, args.data_bitrate, options)
    except TransportError as exc:
        print(f"sim_device: {exc}", file=sys.stderr)
        return 2
    try:
        device = device_from_description(desc, transport, initial_q=q0, watchdog_timeout=args.watchdog,
                                         peak_time=args.peak_time, fd=args.fd,
                                         holding_brake=not args.no_holding_brake)
    except (ConfigError, ProtocolError, ValueError) as exc:
        transport.shutdown()
        print(f"sim_device: {exc}", file=sys.stderr)
        return 2

    stop = threading.Event()

    def _on_signal(signum, frame):
        stop.set()

    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    timer = None
    if args.duration > 0:
        timer = threading.Timer(args.duration, stop.set)
        timer.daemon = True
        timer.start()
    # the objects of start-up out of the collector's reach: a full collection of them took
    # tens of ms mid-run, long enough for the bridge to fault on lost feedback (as with the
    # nodes: ros_plumbing.node_main)
    freeze_start_up_objects(collect=True)
    log.info("serving %s (%d axes) on %s:%s, %s", desc.name, desc.model.n, args.interface, args.channel,
             "CAN FD" if args.fd else "classic CAN")
    try:
        # in the main thread: signal handlers run between frames
        device.run(stop, priority=args.realtime_priority)
    finally:
        if timer is not None:
            timer.cancel()
        device.stop()
        for s, h in previous.items():
            signal.signal(s, h)
    # one line a supervisor can parse (ast.literal_eval): the counters, the state, the last error
    log.info("stopped: %s", dict(device.counters(), state=device.state_name, last_error=device.last_error))
    return 0


if __name__ == "__main__":
    sys.exit(main())
