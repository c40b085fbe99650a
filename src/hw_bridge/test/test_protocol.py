"""The DBC, the precompiled codecs (they must agree with cantools), the axis layouts
and the bus-load figures (pinned to values worked out by hand in docs/PROTOCOL.md)."""
import math

import cantools
import pytest
from hypothesis import given, settings, strategies as st

from hw_bridge import protocol as P


def test_dbc_loads_strictly_and_is_package_data():
    db = cantools.database.load_file(P.dbc_path(), strict=True)
    assert {m.name for m in db.messages} == set(P.CODECS)
    ids = [m.frame_id for m in db.messages]
    assert len(ids) == len(set(ids))
    assert all(not m.is_extended_frame and m.frame_id < 0x800 for m in db.messages)


def test_every_frame_has_a_direction_and_a_fitting_length():
    for c in P.CODECS.values():
        assert c.sender in (P.BRIDGE, P.DAQ), c.name
        assert c.length in P.FD_LENGTHS and (c.is_fd or c.length <= 8), c.name
        bits = max(s.start + s.length for s in c.message.signals)
        assert bits <= 8 * c.length, c.name


def test_estop_has_the_highest_priority():
    assert P.ESTOP.frame_id == min(c.frame_id for c in P.CODECS.values())


def test_state_constants_come_from_the_dbc_value_tables():
    assert P.DEVICE_STATES == {"disabled": 0, "enabled": 1, "estop": 2, "watchdog": 3, "fault": 4}
    assert P.BRIDGE_STATES == {"disabled": 0, "enabled": 1, "timeout": 2, "estop": 3, "fault": 4}
    for name in ("FB_A", "FB_B", "FB_C", "FD_FB"):
        sig = P.DATABASE.get_message_by_name(name).get_signal_by_name("state")
        assert {str(v): k for k, v in sig.choices.items()} == P.DEVICE_STATES


def _raw_values(codec):
    strategies = []
    for s in codec.message.signals:
        if s.is_signed:
            strategies.append(st.integers(-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1))
        else:
            strategies.append(st.integers(0, (1 << s.length) - 1))
    return st.tuples(*strategies)


@pytest.mark.parametrize("name", sorted(P.CODECS))
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_fast_codec_agrees_with_cantools(name, data):
    codec = P.CODECS[name]
    values = data.draw(_raw_values(codec))
    fast = codec.encode(values)
    ref = codec.message.encode(dict(zip(codec.signals, values)), scaling=False, strict=False)
    assert fast == ref
    assert codec.decode(fast) == list(values)
    raw = data.draw(st.binary(min_size=codec.length, max_size=codec.length))
    decoded = codec.message.decode(raw, decode_choices=False, scaling=False)
    assert codec.decode(raw) == [decoded[s] for s in codec.signals]


def test_out_of_range_values_raise_instead_of_wrapping():
    with pytest.raises(P.ProtocolError):
        P.CODECS["CMD_A"].encode([40000, 0, 0, 0])
    with pytest.raises(P.ProtocolError):
        P.CODECS["FB_A"].encode([1 << 24, 0, 0, 0, 0, 0, 0])


@pytest.mark.parametrize("fd", [False, True])
@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_layouts_cover_every_axis_once(n, fd):
    L = P.AxisLayout(n, fd)
    assert sorted(a for f in L.commands for a in f.axes) == list(range(n))
    assert sorted(a for f in L.feedback for a in f.axes) == list(range(n))
    if fd:
        assert len(L.commands) == 1 and len(L.feedback) == 1
    else:
        assert len(L.commands) == math.ceil(n / 3) and len(L.feedback) == math.ceil(n / 2)


def test_too_many_axes_is_a_clear_error():
    assert P.max_axes(False) == 6 and P.max_axes(True) == 6
    with pytest.raises(P.ProtocolError, match="at most 6 axes"):
        P.AxisLayout(7, False)


@pytest.mark.parametrize("fd", [False, True])
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_command_and_feedback_round_trip(fd, data):
    n = data.draw(st.integers(1, 6))
    L = P.AxisLayout(n, fd)
    codes = data.draw(st.lists(st.integers(-32768, 32767), min_size=n, max_size=n))
    seq = data.draw(st.integers(0, 10_000))
    frames = L.command_frames(codes, seq)
    got = {}
    for m in frames:
        assert m.is_fd == fd and len(m.data) == P.BY_ID[m.arbitration_id].length
        g = L.command_index[m.arbitration_id]
        s, vals = L.decode_command(g, m.data)
        assert s == seq & 0xFF
        got.update(zip(L.commands[g].axes, vals))
    assert [got[a] for a in range(n)] == codes
    counts = data.draw(st.lists(st.integers(0, (1 << 24) - 1), min_size=n, max_size=n))
    ilim = data.draw(st.lists(st.booleans(), min_size=n, max_size=n))
    state = data.draw(st.integers(0, 4))
    frames = L.feedback_frames(counts, state, ilim, True, seq)
    c_got, i_got = {}, {}
    for m in frames:
        g = L.feedback_index[m.arbitration_id]
        sample, st_, stale, cnts, lims = L.decode_feedback(g, m.data)
        assert (sample, st_, stale) == (seq & 0xFF, state, 1)
        c_got.update(zip(L.feedback[g].axes, cnts))
        i_got.update(zip(L.feedback[g].axes, lims))
    assert [c_got[a] for a in range(n)] == counts
    assert [bool(i_got[a]) for a in range(n)] == ilim


# ----------------------------------------------------------------- bus load
def test_classic_frame_bits_match_the_literature():
    # worked by hand (docs/PROTOCOL.md): 8-byte frame 111 (no stuffing) to 135 (worst case) bits, 0-byte 47 to 55
    assert P.classic_frame_bits(8, stuffing=False) == 111
    assert P.classic_frame_bits(8) == 135
    assert P.classic_frame_bits(0, stuffing=False) == 47
    assert P.classic_frame_bits(0) == 55
    # the frames of this protocol: SYNC (1 byte), command (7), heartbeat (2)
    assert P.classic_frame_bits(1) == 47 + 8 + 10
    assert P.classic_frame_bits(7) == 47 + 56 + 22
    assert P.classic_frame_bits(2) == 47 + 16 + 12
    assert P.classic_frame_bits(8, extended=True) == 67 + 64 + 29


def test_fd_frame_bits_worked_by_hand():
    # 16 bytes: nominal 17 + 13 + 4 stuff = 34; data 5 + 128 + 4 + 17 + 6 fixed + (37 - 4) stuff = 193
    assert P.fd_frame_bits(16) == (34, 193)
    # 24 bytes: CRC-21 with 7 fixed stuff bits; dynamic stuff floor(213/4) = 53, 4 of them nominal
    assert P.fd_frame_bits(24) == (34, 5 + 192 + 4 + 21 + 7 + 49)
    assert P.fd_frame_bits(24, stuffing=False) == (30, 5 + 192 + 4 + 21 + 7)
    with pytest.raises(P.ProtocolError):
        P.fd_frame_bits(9)


@pytest.mark.parametrize("n, bitrate, fd, dbr, busy_us", [
    # classic, 1 Mbit/s, 6 axes: SYNC 65 + 2 x CMD 125 + 3 x FB 135 + (HB 75 + STATUS 135) / 100
    (6, 1_000_000, False, None, 65 + 2 * 125 + 3 * 135 + (75 + 135) / 100),
    # classic, 500 kbit/s, 6 axes: twice the time -> 144 %, does not fit
    (6, 500_000, False, None, 2 * (65 + 2 * 125 + 3 * 135 + (75 + 135) / 100)),
    # classic, 500 kbit/s, 2 axes: SYNC + CMD_A + FB_A
    (2, 500_000, False, None, 2 * (65 + 125 + 135 + (75 + 135) / 100)),
    (2, 1_000_000, False, None, 65 + 125 + 135 + (75 + 135) / 100),
    # FD 500 k / 2 M: SYNC classic 130, FD_CMD 34/0.5 + 193/2 = 164.5, FD_FB 68 + 139 = 207
    (6, 500_000, True, 2_000_000, 130 + 164.5 + 207 + (150 + 270) / 100),
    # FD 1 M / 5 M: SYNC 65, FD_CMD 34 + 38.6, FD_FB 34 + 55.6
    (6, 1_000_000, True, 5_000_000, 65 + 34 + 38.6 + 34 + 55.6 + (75 + 135) / 100),
])
def test_bus_load_pinned_to_hand_checked_values(n, bitrate, fd, dbr, busy_us):
    r = P.bus_load(n, bitrate, fd, dbr)
    assert r["busy_us"] == pytest.approx(busy_us, abs=1e-9)
    assert r["load"] == pytest.approx(busy_us / 1000.0, abs=1e-12)


def test_bus_load_table_says_what_fits():
    rows = {(r["axes"], r["layout"], r["bitrate"], r["data_bitrate"]): r for r in P.bus_load_table()}
    assert rows[(6, "classic", 1_000_000, None)]["load_worst"] == pytest.approx(0.7221)
    assert rows[(6, "classic", 500_000, None)]["load_worst"] > 1.0          # does not fit
    assert rows[(2, "classic", 500_000, None)]["load_worst"] < 0.7
    assert all(r["load_no_stuffing"] < r["load_worst"] for r in rows.values())


def test_wire_time_of_received_frames():
    m = P.CODECS["FB_A"].frame([0] * 7)
    assert P.wire_time(m, 1e6, 2e6) == pytest.approx(135e-6)
    fd = P.CODECS["FD_FB"].frame([0] * len(P.CODECS["FD_FB"].signals))
    assert P.wire_time(fd, 1e6, 5e6) == pytest.approx(34e-6 + 278 / 5e6)


def _reference_command_frames(layout, codes, seq):
    out = []
    for f in layout.commands:
        vals = [0] * len(f.codec.signals)
        for a, pos in zip(f.axes, f.dac_pos):
            vals[pos] = int(codes[a])
        vals[f.seq_pos] = seq & 0xFF
        out.append(f.codec.slow_encode(vals))
    return out


def _reference_feedback_frames(layout, counts, state, ilim, stale, sample):
    out = []
    for f in layout.feedback:
        vals = [0] * len(f.codec.signals)
        for a, cp, ip in zip(f.axes, f.count_pos, f.ilim_pos):
            vals[cp] = int(counts[a])
            vals[ip] = 1 if ilim[a] else 0
        vals[f.state_pos], vals[f.stale_pos], vals[f.sample_pos] = state, 1 if stale else 0, sample & 0xFF
        out.append(f.codec.slow_encode(vals))
    return out


@pytest.mark.parametrize("fd", [False, True])
@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_generated_layout_functions_match_the_signal_by_signal_reference(n, fd, data):
    """The layouts' straight-line functions (generated at import) against a plain loop
    over the signals with the reference encoder."""
    L = P.AxisLayout(n, fd)
    codes = [data.draw(st.integers(-32768, 32767)) for _ in range(n)]
    seq = data.draw(st.integers(0, 1000))
    frames = L.command_frames(codes, seq)
    assert [bytes(m.data) for m in frames] == _reference_command_frames(L, codes, seq)
    assert all(m.arbitration_id == f.codec.frame_id and m.is_fd == fd and not m.is_extended_id
               for m, f in zip(frames, L.commands))
    for g, m in enumerate(frames):
        s, vals = L.decode_command(g, m.data)
        assert s == seq & 0xFF and vals == [codes[a] for a in L.commands[g].axes]
    counts = [data.draw(st.integers(0, (1 << 24) - 1)) for _ in range(n)]
    ilim = [data.draw(st.booleans()) for _ in range(n)]
    state, stale, sample = data.draw(st.integers(0, 4)), data.draw(st.booleans()), data.draw(st.integers(0, 999))
    fb = L.feedback_frames(counts, state, ilim, stale, sample)
    assert [bytes(m.data) for m in fb] == _reference_feedback_frames(L, counts, state, ilim, stale, sample)
    for g, m in enumerate(fb):
        axes = L.feedback[g].axes
        assert L.decode_feedback(g, m.data) == (sample & 0xFF, state, int(stale), [counts[a] for a in axes],
                                                [int(ilim[a]) for a in axes])
