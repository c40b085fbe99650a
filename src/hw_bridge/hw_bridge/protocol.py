"""The CAN protocol between the bridge and the DAQ (docs/PROTOCOL.md).

``hw_bridge.dbc`` (package data) is the one definition of every frame; this module
reads it with ``cantools`` at import and derives everything else from it:

* :class:`FrameCodec` - a precompiled codec per DBC message for the hot path.  All
  signals of the protocol are little-endian integers with scale 1, so a frame is
  one little-endian integer and each signal a bit field of it; encoding and
  decoding are a few shifts and masks (about 1 us, against 6-17 us for
  ``cantools``), generated at import as one straight-line Python function per
  frame (no loop over the signals: every bytecode counts right after the bridge's
  1 ms sleep).  ``test_protocol.py`` checks that they agree with cantools on random
  values and random bytes.
* :class:`AxisLayout` - which frames carry which axes for ``n`` axes, classic or
  CAN FD: the axis of a signal is the number in its name (``dac_3``, ``count_3``,
  ``ilim_3``), so adding frames to the DBC extends the axis count without code.
* :func:`bus_load` - the bus load a layout implies, with worst-case bit stuffing.

Frame direction comes from the DBC senders (``BRIDGE`` or ``DAQ``); state codes
from its value tables.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import resources

import can
import cantools

DBC_NAME = "hw_bridge.dbc"


class ProtocolError(ValueError):
    """The DBC does not support a request (e.g. too many axes), or a value does not fit a signal."""


def dbc_text() -> str:
    return resources.files("hw_bridge").joinpath(DBC_NAME).read_text(encoding="utf-8")


def dbc_path() -> str:
    """Filesystem path of the installed DBC (for tools such as ``cantools monitor``)."""
    return str(resources.files("hw_bridge").joinpath(DBC_NAME))


DATABASE = cantools.database.load_string(dbc_text(), database_format="dbc", strict=True)

BRIDGE = "BRIDGE"
DAQ = "DAQ"


class FrameCodec:
    """Precompiled bit-field codec of one DBC message, on raw integer signal values.

    ``signals`` is the DBC's signal order; ``encode(values) -> bytes`` takes one
    integer per signal in that order (``index[name]`` gives the position),
    ``decode(data) -> list`` returns them (``data`` must be ``length`` bytes).
    Values outside a signal's raw range raise :class:`ProtocolError` rather than
    wrap (a wrapped DAC word would flip the sign of a torque).
    """

    __slots__ = ("message", "name", "frame_id", "length", "is_fd", "sender", "signals", "index",
                 "_fields", "_ranges", "cycle_time_ms", "encode", "decode")

    def __init__(self, message):
        self.message = message
        self.name = message.name
        self.frame_id = message.frame_id
        self.length = message.length
        self.is_fd = bool(message.is_fd)
        self.sender = message.senders[0] if message.senders else ""
        self.cycle_time_ms = message.cycle_time or 0
        if message.is_extended_frame:
            raise ProtocolError(f"{self.name}: the protocol uses standard 11-bit identifiers only")
        fields, ranges, names = [], [], []
        for s in message.signals:
            if s.byte_order != "little_endian" or s.is_float or s.multiplexer_ids \
                    or s.scale != 1 or s.offset != 0:
                raise ProtocolError(f"{self.name}.{s.name}: the fast codec supports little-endian "
                                    "integer signals with scale 1 and offset 0 only")
            mask = (1 << s.length) - 1
            fields.append((s.start, mask, s.length if s.is_signed else 0))
            if s.is_signed:
                ranges.append((-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1))
            else:
                ranges.append((0, mask))
            names.append(s.name)
        self._fields = tuple(fields)
        self._ranges = tuple(ranges)
        self.signals = tuple(names)
        self.index = {name: i for i, name in enumerate(names)}

        self.encode, self.decode = _compile_codec(self)

    def slow_encode(self, values) -> bytes:
        """The reference of the generated :attr:`encode` (and the source of its errors)."""
        v = 0
        for (start, mask, _), (lo, hi), x in zip(self._fields, self._ranges, values):
            if x < lo or x > hi:
                raise ProtocolError(f"{self.name}: value {x} outside the raw range [{lo}, {hi}]")
            v |= (x & mask) << start
        return v.to_bytes(self.length, "little")

    def decode_dict(self, data) -> dict:
        return dict(zip(self.signals, self.decode(data)))

    def frame(self, values) -> can.Message:
        """A python-can message with this frame's id, FD flags and encoded data."""
        return make_message(self, self.encode(values))

    def accepts(self, msg: can.Message) -> bool:
        """Is ``msg`` a well-formed instance of this frame (id, length, FD flag)?"""
        return (not msg.is_extended_id and not msg.is_remote_frame and not msg.is_error_frame
                and len(msg.data) == self.length and bool(msg.is_fd) == self.is_fd)


def _compile_codec(codec: "FrameCodec"):
    """Straight-line encode/decode functions for one frame's bit fields."""
    k = len(codec._fields)
    names = [f"v{i}" for i in range(k)]
    checks = " or ".join(f"not {lo} <= {n} <= {hi}" for n, (lo, hi) in zip(names, codec._ranges)) or "False"
    terms = " | ".join(f"(({n} & {mask}) << {start})" for n, (start, mask, _) in zip(names, codec._fields)) or "0"
    unpack = (", ".join(names) + ("," if k == 1 else "") + " = values") if k else "() = tuple(values)"
    enc = (f"def encode(values):\n"
           f"    {unpack}\n"
           f"    if {checks}:\n"
           f"        return slow(values)\n"
           f"    return ({terms}).to_bytes({codec.length}, 'little')\n")
    fields = []
    for start, mask, signed in codec._fields:
        x = f"((v >> {start}) & {mask})"
        if signed:
            x = f"({x} - ((v >> {start + signed - 1}) & 1) * {1 << signed})"
        fields.append(x)
    dec = (f"def decode(data):\n"
           f"    v = from_bytes(data, 'little')\n"
           f"    return [{', '.join(fields)}]\n")
    scope = {"slow": codec.slow_encode, "from_bytes": int.from_bytes}
    exec(compile(enc + dec, f"<codec {codec.name}>", "exec"), scope)  # noqa: S102 - generated from the DBC
    return scope["encode"], scope["decode"]


def make_message(codec: FrameCodec, data: bytes) -> can.Message:
    return can.Message(0.0, codec.frame_id, False, False, False, None, None, data, codec.is_fd, True,
                       codec.is_fd)


CODECS: dict[str, FrameCodec] = {m.name: FrameCodec(m) for m in DATABASE.messages}
BY_ID: dict[int, FrameCodec] = {c.frame_id: c for c in CODECS.values()}

ESTOP = CODECS["ESTOP"]
DEVICE_ERROR = CODECS["DEVICE_ERROR"]
CONTROL = CODECS["CONTROL"]
SYNC = CODECS["SYNC"]
HEARTBEAT = CODECS["HEARTBEAT"]
DEVICE_STATUS = CODECS["DEVICE_STATUS"]


def _choices(message: str, signal: str) -> dict[str, int]:
    sig = DATABASE.get_message_by_name(message).get_signal_by_name(signal)
    return {str(name): int(value) for value, name in sig.choices.items()}


#: DAQ states (DEVICE_STATUS.state, FB_*.state) and bridge states (HEARTBEAT.state)
DEVICE_STATES = _choices("DEVICE_STATUS", "state")
DEVICE_STATE_NAMES = {v: k for k, v in DEVICE_STATES.items()}
BRIDGE_STATES = _choices("HEARTBEAT", "state")
BRIDGE_STATE_NAMES = {v: k for k, v in BRIDGE_STATES.items()}
ERROR_CODES = _choices("DEVICE_ERROR", "code")
ERROR_NAMES = {v: k for k, v in ERROR_CODES.items()}
ESTOP_SOURCES = _choices("ESTOP", "source")

DEV_DISABLED = DEVICE_STATES["disabled"]
DEV_ENABLED = DEVICE_STATES["enabled"]
DEV_ESTOP = DEVICE_STATES["estop"]
DEV_WATCHDOG = DEVICE_STATES["watchdog"]
DEV_FAULT = DEVICE_STATES["fault"]

_AXIS_SIGNAL = re.compile(r"^(dac|count|ilim)_(\d+)$")


@dataclass(frozen=True)
class CommandFrame:
    codec: FrameCodec
    axes: tuple[int, ...]        # robot axes carried by this frame
    dac_pos: tuple[int, ...]     # their signal positions
    seq_pos: int


@dataclass(frozen=True)
class FeedbackFrame:
    codec: FrameCodec
    axes: tuple[int, ...]
    count_pos: tuple[int, ...]
    ilim_pos: tuple[int, ...]
    state_pos: int
    stale_pos: int
    sample_pos: int


def _axis_signals(codec: FrameCodec, kind: str) -> dict[int, int]:
    out = {}
    for name, pos in codec.index.items():
        m = _AXIS_SIGNAL.match(name)
        if m and m.group(1) == kind:
            out[int(m.group(2))] = pos
    return out


def max_axes(fd: bool) -> int:
    """The largest axis count the DBC's classic (``fd=False``) or FD layout carries."""
    cmd, fb = set(), set()
    for c in CODECS.values():
        if c.is_fd == fd:
            cmd |= set(_axis_signals(c, "dac")) if c.sender == BRIDGE else set()
            fb |= set(_axis_signals(c, "count")) if c.sender == DAQ else set()
    n = 0
    while n in cmd and n in fb:
        n += 1
    return n


class AxisLayout:
    """The command and feedback frames that carry ``n`` axes (classic or CAN FD).

    Bridge side: :meth:`command_frames` and :meth:`decode_feedback`; device side:
    :meth:`decode_command` and :meth:`feedback_frames`.  Axis slots of a frame
    beyond ``n`` are sent as 0 and ignored on reception.
    """

    def __init__(self, n: int, fd: bool):
        if not isinstance(n, int) or n < 1:
            raise ProtocolError(f"axis count must be a positive integer, got {n!r}")
        limit = max_axes(fd)
        if n > limit:
            raise ProtocolError(f"the DBC's {'CAN FD' if fd else 'classic'} layout carries at most "
                                f"{limit} axes, the robot has {n}")
        self.n = n
        self.fd = fd
        cmds, fbs = [], []
        for c in sorted(CODECS.values(), key=lambda c: c.frame_id):
            if c.is_fd != fd:
                continue
            dac = _axis_signals(c, "dac")
            cnt = _axis_signals(c, "count")
            if c.sender == BRIDGE and dac and min(dac) < n:
                axes = tuple(a for a in sorted(dac) if a < n)
                cmds.append(CommandFrame(c, axes, tuple(dac[a] for a in axes), c.index["seq"]))
            elif c.sender == DAQ and cnt and min(cnt) < n:
                ilim = _axis_signals(c, "ilim")
                axes = tuple(a for a in sorted(cnt) if a < n)
                fbs.append(FeedbackFrame(c, axes, tuple(cnt[a] for a in axes), tuple(ilim[a] for a in axes),
                                         c.index["state"], c.index["stale"], c.index["sample"]))
        self.commands: tuple[CommandFrame, ...] = tuple(cmds)
        self.feedback: tuple[FeedbackFrame, ...] = tuple(fbs)
        for kind, frames in (("command", cmds), ("feedback", fbs)):
            covered = sorted(a for f in frames for a in f.axes)
            if covered != list(range(n)):
                raise ProtocolError(f"the DBC's {kind} frames cover axes {covered}, expected 0..{n - 1} once each")
        self.command_index = {f.codec.frame_id: i for i, f in enumerate(cmds)}
        self.feedback_index = {f.codec.frame_id: i for i, f in enumerate(fbs)}

        self._compile()

    def _compile(self) -> None:
        """Generate the per-sample functions of this layout as straight-line code
        (the signal positions written in), bound as :meth:`command_frames`,
        :meth:`feedback_frames`, and used by the two decoders."""
        scope = {"make": make_message}
        src = []
        items = []
        for i, f in enumerate(self.commands):
            scope[f"c{i}"] = f.codec
            scope[f"enc{i}"] = f.codec.encode
            vals = ["0"] * len(f.codec.signals)
            for a, pos in zip(f.axes, f.dac_pos):
                vals[pos] = f"int(codes[{a}])"
            vals[f.seq_pos] = "seq"
            items.append(f"make(c{i}, enc{i}([{', '.join(vals)}]))")
        src.append("def command_frames(codes, seq):\n    seq &= 255\n"
                   f"    return [{', '.join(items)}]\n")
        items = []
        for i, f in enumerate(self.feedback):
            scope[f"f{i}"] = f.codec
            scope[f"fenc{i}"] = f.codec.encode
            vals = ["0"] * len(f.codec.signals)
            for a, cp, ip in zip(f.axes, f.count_pos, f.ilim_pos):
                vals[cp] = f"int(counts[{a}])"
                vals[ip] = f"(1 if ilim[{a}] else 0)"
            vals[f.state_pos] = "state"
            vals[f.stale_pos] = "st"
            vals[f.sample_pos] = "sm"
            items.append(f"make(f{i}, fenc{i}([{', '.join(vals)}]))")
        src.append("def feedback_frames(counts, state, ilim, stale, sample):\n"
                   "    st = 1 if stale else 0\n    sm = sample & 255\n"
                   f"    return [{', '.join(items)}]\n")
        for i, f in enumerate(self.feedback):
            scope[f"fdec{i}"] = f.codec.decode
            src.append(f"def decode_feedback{i}(data):\n    v = fdec{i}(data)\n"
                       f"    return (v[{f.sample_pos}], v[{f.state_pos}], v[{f.stale_pos}], "
                       f"[{', '.join(f'v[{p}]' for p in f.count_pos)}], "
                       f"[{', '.join(f'v[{p}]' for p in f.ilim_pos)}])\n")
        for i, f in enumerate(self.commands):
            scope[f"cdec{i}"] = f.codec.decode
            src.append(f"def decode_command{i}(data):\n    v = cdec{i}(data)\n"
                       f"    return v[{f.seq_pos}], [{', '.join(f'v[{p}]' for p in f.dac_pos)}]\n")
        exec(compile("".join(src), f"<layout {self.n} {'fd' if self.fd else 'classic'}>", "exec"), scope)  # noqa: S102
        self._command_frames = scope["command_frames"]
        self._feedback_frames = scope["feedback_frames"]
        self._decode_feedback = tuple(scope[f"decode_feedback{i}"] for i in range(len(self.feedback)))
        self._decode_command = tuple(scope[f"decode_command{i}"] for i in range(len(self.commands)))

    # -------------------------------------------------------------- bridge side
    def command_frames(self, codes, seq: int) -> list[can.Message]:
        """One command set: DAC codes (n ints) for the measurement of sample ``seq``."""
        return self._command_frames(codes, seq)

    def decode_feedback(self, group: int, data) -> tuple[int, int, int, list[int], list[int]]:
        """(sample, state, stale, counts of the group's axes, ilim bits of them)."""
        return self._decode_feedback[group](data)

    # -------------------------------------------------------------- device side
    def decode_command(self, group: int, data) -> tuple[int, list[int]]:
        """(seq, DAC codes of the group's axes)."""
        return self._decode_command[group](data)

    def feedback_frames(self, counts, state: int, ilim, stale: int, sample: int) -> list[can.Message]:
        """The feedback of one sample: counter values (n, in [0, 2^24)), ilim bits (n)."""
        return self._feedback_frames(counts, state, ilim, stale, sample)

    def per_sample_frames(self) -> list[FrameCodec]:
        """Frames on the bus every sample: SYNC, the command set, the feedback."""
        return [SYNC] + [f.codec for f in self.commands] + [f.codec for f in self.feedback]


# --------------------------------------------------------------------- bus load
#: CAN FD data lengths (ISO 11898-1:2015)
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def classic_frame_bits(data_bytes: int, stuffing: bool = True, extended: bool = False) -> int:
    """Bits on the wire of a classic data frame, including the 3-bit intermission.

    11-bit identifier: 47 fixed bits + 8 per data byte; worst-case stuffing adds
    floor((34 + 8 s - 1) / 4) bits: the 34 + 8 s bits from SOF to the end of the CRC
    are subject to stuffing, and a stuff bit can follow the first 5 and then every 4
    further bits (Tindell, Burns & Wellings 1994; Davis et al. 2007).  29-bit
    identifier: 67 + 8 s fixed bits, 54 + 8 s of them stuffed.
    """
    if not 0 <= data_bytes <= 8:
        raise ProtocolError(f"classic CAN carries 0..8 data bytes, got {data_bytes}")
    fixed, stuffed = (67, 54) if extended else (47, 34)
    bits = fixed + 8 * data_bytes
    if stuffing:
        bits += (stuffed + 8 * data_bytes - 1) // 4
    return bits


def fd_frame_bits(data_bytes: int, stuffing: bool = True) -> tuple[int, int]:
    """(bits at the nominal rate, bits at the data rate) of a CAN FD frame with an
    11-bit identifier and bit-rate switching, including the 3-bit intermission.

    Nominal rate: SOF, 11-bit id, RRS, IDE, FDF, res, BRS (17 bits), then CRC
    delimiter, ACK, ACK delimiter, EOF, intermission (13 bits; the switch back
    happens inside the CRC delimiter, counted at the slower rate).  Data rate: ESI
    and DLC (5), the data, stuff-bit count (4), CRC (17 bits up to 16 data bytes,
    else 21) and its fixed stuff bits (6 or 7).  Worst-case dynamic stuffing over
    the 22 + 8 s bits from SOF to the end of the data is floor((21 + 8 s) / 4) bits,
    of which at most 4 fall in the 17 arbitration bits; they are counted there
    (the slower phase), the rest at the data rate.
    """
    if data_bytes not in FD_LENGTHS:
        raise ProtocolError(f"CAN FD data length must be one of {FD_LENGTHS}, got {data_bytes}")
    crc, fixed = (17, 6) if data_bytes <= 16 else (21, 7)
    nominal = 17 + 13
    data = 5 + 8 * data_bytes + 4 + crc + fixed
    if stuffing:
        total = (22 + 8 * data_bytes - 1) // 4
        in_arbitration = min(total, (17 - 1) // 4)
        nominal += in_arbitration
        data += total - in_arbitration
    return nominal, data


def frame_time(codec: FrameCodec, bitrate: float, data_bitrate: float | None = None,
               stuffing: bool = True) -> float:
    """Seconds one frame occupies the bus (classic frames at ``bitrate``; FD frames
    with arbitration at ``bitrate`` and data at ``data_bitrate``)."""
    if codec.is_fd:
        if not data_bitrate:
            raise ProtocolError(f"{codec.name} is a CAN FD frame: give data_bitrate")
        nb, db = fd_frame_bits(codec.length, stuffing)
        return nb / bitrate + db / data_bitrate
    return classic_frame_bits(codec.length, stuffing) / bitrate


def bus_load(n_axes: int, bitrate: float, fd: bool = False, data_bitrate: float | None = 2_000_000,
             period: float = 1e-3, stuffing: bool = True) -> dict:
    """Bus load of ``n_axes`` at one sample per ``period`` for the classic or FD layout.

    Counts, per sample: SYNC, the layout's command set and feedback frames (DBC
    cycle time 1 ms = one per sample), and the periodic frames with a longer DBC
    cycle time (HEARTBEAT, DEVICE_STATUS at 100 ms) pro rata.  Event frames
    (CONTROL, ESTOP, DEVICE_ERROR) are not counted.  SYNC and the periodic frames
    are classic frames on an FD bus too.  Returns ``load`` (fraction of the bus
    time), ``busy_us`` (bus time per period) and the per-frame breakdown.
    """
    layout = AxisLayout(n_axes, fd)
    rows = []
    for codec in layout.per_sample_frames():
        rows.append((codec, 1.0))
    for codec in (HEARTBEAT, DEVICE_STATUS):
        rows.append((codec, period / (codec.cycle_time_ms * 1e-3)))
    busy = 0.0
    frames = []
    for codec, per_period in rows:
        t = frame_time(codec, bitrate, data_bitrate if fd else None, stuffing)
        busy += t * per_period
        frames.append({"frame": codec.name, "bytes": codec.length, "fd": codec.is_fd,
                       "per_period": per_period, "time_us": t * 1e6})
    return {"axes": n_axes, "layout": "fd" if fd else "classic", "bitrate": bitrate,
            "data_bitrate": data_bitrate if fd else None, "period": period, "stuffing": stuffing,
            "busy_us": busy * 1e6, "load": busy / period, "frames": frames}


def bus_load_table(axes=(2, 6), bitrates=(500_000, 1_000_000), data_bitrates=(2_000_000, 5_000_000),
                   period: float = 1e-3) -> list[dict]:
    """The figures of docs/PROTOCOL.md: classic and FD, worst-case stuffing and none."""
    rows = []
    for n in axes:
        for br in bitrates:
            for fd, dbr in [(False, None)] + [(True, d) for d in data_bitrates]:
                worst = bus_load(n, br, fd, dbr, period, True)
                best = bus_load(n, br, fd, dbr, period, False)
                rows.append({"axes": n, "layout": worst["layout"], "bitrate": br, "data_bitrate": dbr,
                             "load_worst": round(worst["load"], 4), "load_no_stuffing": round(best["load"], 4),
                             "busy_us_worst": round(worst["busy_us"], 2)})
    return rows


_TIME_CACHE: dict = {}


def wire_time(msg: can.Message, bitrate: float, data_bitrate: float) -> float:
    """Worst-case bus time (s) of a message seen on the bus (for the measured bus load).

    FD messages are rounded up to the next FD length; classic ones count at most 8
    bytes (a longer classic message cannot exist on a real bus)."""
    key = (bool(msg.is_fd), len(msg.data), bool(msg.is_extended_id), bitrate, data_bitrate)
    t = _TIME_CACHE.get(key)
    if t is None:
        n = len(msg.data)
        if msg.is_fd:
            n = next((x for x in FD_LENGTHS if x >= n), 64)
            nb, db = fd_frame_bits(n)
            if msg.is_extended_id:
                nb += 18 + 2 + 4   # 18 more identifier bits, SRR, IDE moved; their stuffing
            t = nb / bitrate + db / data_bitrate
        else:
            t = classic_frame_bits(min(n, 8), True, bool(msg.is_extended_id)) / bitrate
        if len(_TIME_CACHE) < 256:
            _TIME_CACHE[key] = t
    return t


def dac_word_bits() -> int:
    """Width of the DBC's DAC words (a DAQ's bipolar DAC code must fit)."""
    return CODECS["CMD_A"].message.get_signal_by_name("dac_0").length


def counter_bits() -> int:
    """Width of the DBC's encoder counter fields (the DAQ's counters must match)."""
    return CODECS["FB_A"].message.get_signal_by_name("count_0").length
