"""ros_plumbing.cdr against rclpy's own serialization: the JointState the bridge writes
as bytes is the message rclpy writes, and the Float64MultiArray reader returns what
rclpy reads."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

pytest.importorskip("rclpy")
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout  # noqa: E402

from ros_plumbing.cdr import JointStateWriter, parse_float64_multiarray  # noqa: E402

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
names = st.lists(st.text(alphabet="abcdefghijklmnopqrstuvwxyz_0123456789", min_size=1, max_size=12),
                 min_size=1, max_size=6, unique=True)


@settings(max_examples=60, deadline=None)
@given(names=names, data=st.data())
def test_joint_state_bytes_read_back_as_the_message(names, data):
    n = len(names)
    w = JointStateWriter(names)
    assert w.usable, w.why_not
    pos, vel, eff = (data.draw(st.lists(finite, min_size=n, max_size=n)) for _ in range(3))
    stamp = data.draw(st.integers(0, (2 ** 31 - 1) * 10 ** 9))
    raw = w.fill(stamp, np.array(pos), vel, eff)
    assert isinstance(raw, bytes)
    msg = deserialize_message(raw, JointState)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(stamp, 10 ** 9)
    assert msg.header.frame_id == "" and list(msg.name) == names
    assert list(msg.position) == pos and list(msg.velocity) == vel and list(msg.effort) == eff
    # rclpy writes the same bytes (padding aside, which CDR leaves open)
    ref = JointState(name=names, position=pos, velocity=vel, effort=eff)
    ref.header.stamp.sec, ref.header.stamp.nanosec = divmod(stamp, 10 ** 9)
    theirs = serialize_message(ref)
    mask = w._padding_mask()
    assert len(theirs) == len(raw)
    assert [b for b, p in zip(theirs, mask) if not p] == [b for b, p in zip(raw, mask) if not p]


def test_the_writer_keeps_no_state_between_samples():
    w = JointStateWriter(["a", "b"])
    first = w.fill(5, [1.0, 2.0], [3.0, 4.0], [5.0, 6.0])
    w.fill(7, [9.0, 9.0], [9.0, 9.0], [9.0, 9.0])
    assert w.fill(5, [1.0, 2.0], [3.0, 4.0], [5.0, 6.0]) == first


labels = st.text(max_size=40)


@settings(max_examples=80, deadline=None)
@given(dims=st.lists(st.tuples(labels, st.integers(0, 2 ** 32 - 1), st.integers(0, 2 ** 32 - 1)), max_size=4),
       offset=st.integers(0, 2 ** 32 - 1), values=st.lists(st.floats(width=64), max_size=12))
def test_float64_multiarray_reads_as_rclpy_reads_it(dims, offset, values):
    msg = Float64MultiArray(layout=MultiArrayLayout(
        dim=[MultiArrayDimension(label=lab, size=a, stride=b) for lab, a, b in dims], data_offset=offset),
        data=values)
    raw = serialize_message(msg)
    got = parse_float64_multiarray(raw)
    assert got is not None
    data_offset, data = got
    assert data_offset == offset
    np.testing.assert_array_equal(data, np.array(values, dtype=float))


def test_float64_multiarray_reader_declines_what_it_does_not_know():
    raw = serialize_message(Float64MultiArray(data=[1.0, 2.0, 3.0]))
    assert parse_float64_multiarray(raw)[1].tolist() == [1.0, 2.0, 3.0]
    assert parse_float64_multiarray(b"\x00\x00" + raw[2:]) is None        # big-endian CDR
    assert parse_float64_multiarray(raw[:-8]) is None                      # truncated data
    assert parse_float64_multiarray(raw[:6]) is None
    assert parse_float64_multiarray(b"") is None


def test_float64_multiarray_writer_matches_rclpy_and_reads_back():
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray

    from ros_plumbing.cdr import Float64MultiArrayWriter
    from ros_plumbing.messages import desired_codec
    codec = desired_codec(["x", "y"], ["m", "m"])
    w = Float64MultiArrayWriter(codec.layout, 2 + codec.size)
    assert w.usable, w.why_not
    vals = [3.0, 5.0, 0.1, -0.2, 1e-9, 2.5, -3.5, 7.0]
    back = deserialize_message(w.fill(vals), Float64MultiArray)
    assert list(back.data) == vals and back.layout.dim[0].label == codec.layout.dim[0].label
    assert codec.decode_raw(w.fill(vals))[0] == 3 * 10**9 + 5


def test_joint_state_reader_reads_what_the_bridge_writes_and_refuses_the_rest():
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from ros_plumbing.cdr import JointStateReader, JointStateWriter
    names = ("q1", "q2")
    raw = JointStateWriter(names).fill(1_500_000_000_123, [0.1, 0.2], [-1.0, 2.0], [0.01, 0.02])
    stamp, pos, vel, eff = JointStateReader(names).read(raw)
    assert stamp == 1_500_000_000_123 and pos.tolist() == [0.1, 0.2] and vel.tolist() == [-1.0, 2.0]
    assert eff.tolist() == [0.01, 0.02]
    assert JointStateReader(("q2", "q1")).read(raw) is None           # other names or order
    other = JointState(name=["q1", "q2"], position=[0.1, 0.2], velocity=[1.0], effort=[0.0, 0.0])
    assert JointStateReader(names).read(serialize_message(other)) is None  # wrong length arrays
    assert JointStateReader(names).read(b"\x00\x01\x00\x00" + b"\xff" * 40) is None


def test_stamp_readers_read_the_sample_stamp_from_the_bytes():
    from diagnostic_msgs.msg import DiagnosticArray

    from ros_plumbing.cdr import float64_multiarray_stamp_ns, header_stamp_ns
    from ros_plumbing.messages import effort_codec

    stamp = 1_700_000_123_456_789_012
    js = JointState()
    js.header.stamp.sec, js.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
    arr = DiagnosticArray()
    arr.header.stamp = js.header.stamp
    assert header_stamp_ns(serialize_message(js)) == stamp
    assert header_stamp_ns(serialize_message(arr)) == stamp
    codec = effort_codec(["q1", "q2"], ["N*m", "N*m"])
    assert float64_multiarray_stamp_ns(serialize_message(codec.encode(stamp, np.array([0.5, -0.5])))) == stamp
    # not the stamped layout: no stamp (the caller uses the receive time)
    assert float64_multiarray_stamp_ns(serialize_message(Float64MultiArray(data=[1.5, 2.0]))) is None
    assert header_stamp_ns(b"\x01\x00\x00\x00" + bytes(12)) is None          # big-endian CDR
    assert header_stamp_ns(b"\x00\x01") is None
