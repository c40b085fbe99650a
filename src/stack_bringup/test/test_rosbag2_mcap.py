"""stack_bringup.rosbag2_mcap: the files are rosbag2's MCAP layout, read by independent
libraries (the ``mcap`` reader, ``mcap_ros2``'s decoder), and a file cut off by a crash is
read up to its last complete chunk."""
import os

import pytest
import yaml

pytest.importorskip("rclpy")
from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from stack_bringup import rosbag2_mcap as rb  # noqa: E402

DELIM = "=" * 80


def _msg_file(pkg, name):
    with open(os.path.join(rb._share_dir(pkg), "msg", f"{name}.msg"), encoding="utf-8") as fh:
        return fh.read()


def test_definition_is_the_msg_text_with_its_dependencies_as_rosbag2_concatenates_them():
    expected = (_msg_file("sensor_msgs", "JointState")
                + f"\n{DELIM}\nMSG: std_msgs/Header\n" + _msg_file("std_msgs", "Header")
                + f"\n{DELIM}\nMSG: builtin_interfaces/Time\n" + _msg_file("builtin_interfaces", "Time"))
    assert rb.message_definition("sensor_msgs/msg/JointState") == expected
    # types named without their package (MultiArrayLayout in Float64MultiArray) are the package's
    text = rb.message_definition("std_msgs/msg/Float64MultiArray")
    assert [line for line in text.splitlines() if line.startswith("MSG: ")] == [
        "MSG: std_msgs/MultiArrayLayout", "MSG: std_msgs/MultiArrayDimension"]
    # each dependency once, depth first in sorted order
    heads = [line for line in rb.message_definition("visualization_msgs/msg/MarkerArray").splitlines()
             if line.startswith("MSG: ")]
    assert len(heads) == len(set(heads)) and heads[:3] == [
        "MSG: visualization_msgs/Marker", "MSG: builtin_interfaces/Duration", "MSG: geometry_msgs/Point"]


def test_type_hash_is_the_one_the_middleware_announces():
    import rclpy
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("hash_probe", context=ctx)
        node.create_publisher(JointState, "hash_probe_js", 1)
        (info,) = node.get_publishers_info_by_topic("/hash_probe_js")
        announced = str(info.topic_type_hash)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    assert announced.startswith("RIHS01_")
    assert rb.type_description_hash("sensor_msgs/msg/JointState") == announced


def test_qos_yaml_is_rosbag2s_version_9_form():
    from rclpy.duration import Infinite
    q = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL)
    inf = {"sec": 9223372036, "nsec": 854775807}             # RMW_DURATION_INFINITE, as the graph reports it
    q.deadline = Infinite
    doc = yaml.safe_load(rb.qos_profiles_yaml([q]))
    assert doc == [{"history": "keep_last", "depth": 1, "reliability": "best_effort",
                    "durability": "transient_local", "deadline": inf, "lifespan": {"sec": 0, "nsec": 0},
                    "liveliness": "system_default", "liveliness_lease_duration": {"sec": 0, "nsec": 0},
                    "avoid_ros_namespace_conventions": False}]
    assert rb.qos_profiles_yaml([]) == ""


def _joint_state(k):
    m = JointState(name=["q1", "q2"], position=[0.001 * k, 1.0], velocity=[0.5, -0.5], effort=[k * 1e-3, 0.0])
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(1_000_000_000 + k * 1_000_000, 1_000_000_000)
    return m


def _write(path, count, chunk_size=4096, close=True):
    bag = rb.BagWriter(str(path), chunk_size=chunk_size, run_info={"robot": "fivebar", "duration": "1.5"})
    bag.add_topic("/fivebar/joint_states", "sensor_msgs/msg/JointState",
                  [QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)])
    for k in range(count):
        bag.write("/fivebar/joint_states", 5_000 + k, 1_000_000_000 + k * 1_000_000, serialize_message(_joint_state(k)))
    if close:
        bag.close()
    return bag


def test_a_closed_file_is_a_ros2_bag_that_mcap_ros2_decodes(tmp_path):
    path = tmp_path / "run.mcap"
    _write(path, 500)
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == 500 and summary.statistics.chunk_count > 1
        (channel,) = summary.channels.values()
        schema = summary.schemas[channel.schema_id]
        assert (channel.message_encoding, schema.encoding, schema.name) == ("cdr", "ros2msg",
                                                                            "sensor_msgs/msg/JointState")
        assert yaml.safe_load(channel.metadata["offered_qos_profiles"])[0]["reliability"] == "reliable"
        assert channel.metadata["topic_type_hash"] == rb.type_description_hash("sensor_msgs/msg/JointState")
        decoded = list(reader.iter_decoded_messages())
        assert [d.decoded_message.effort[0] for d in decoded] == [k * 1e-3 for k in range(500)]
        assert [d.message.publish_time for d in decoded] == [1_000_000_000 + k * 1_000_000 for k in range(500)]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert meta[rb.RUN_METADATA] == {"robot": "fivebar", "duration": "1.5"}
    # what rosbag2's BagMetadata decoder reads (rosbag2_storage/yaml.hpp, version 9)
    bag = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])
    assert bag["version"] == 9 and bag["storage_identifier"] == "mcap" and bag["message_count"] == 500
    assert bag["duration"] == {"nanoseconds": 499} and bag["starting_time"] == {"nanoseconds_since_epoch": 5000}
    (topic,) = bag["topics_with_message_count"]
    assert topic["message_count"] == 500
    assert set(topic["topic_metadata"]) == {"name", "type", "serialization_format", "offered_qos_profiles",
                                            "type_description_hash"}
    assert isinstance(topic["topic_metadata"]["offered_qos_profiles"], list)
    for key in ("relative_file_paths", "compression_format", "compression_mode", "custom_data", "ros_distro"):
        assert key in bag
    assert set(bag["files"][0]) == {"path", "starting_time", "duration", "message_count"}
    rec = rb.read_bag(str(path))
    assert rec.complete and rec.types == {"/fivebar/joint_states": "sensor_msgs/msg/JointState"}
    assert len(list(rec.messages())) == 500


@pytest.mark.parametrize("closed", [True, False], ids=["closed", "cut_off"])
def test_messages_are_streamed_a_chunk_at_a_time(tmp_path, closed):
    """The report of a long run reads its file through: the first message comes before the
    rest of the file is decompressed (mcap's indexed reader in file order decompressed every
    chunk first: 0.8 GB for a 4-minute run), and the messages come in the order written."""
    import tracemalloc
    path = tmp_path / "run.mcap"
    _write(path, 60_000, chunk_size=64 * 1024, close=closed)
    size = 60_000 * len(serialize_message(_joint_state(0)))          # ~7 MB of messages
    tracemalloc.start()
    try:
        rec = rb.read_bag(str(path))
        it = rec.messages()
        first = next(it)
        held = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    assert rec.complete == closed
    assert held < size / 10, (held, size)
    stamps = [first[1]] + [m[1] for m in it]
    assert stamps == [5_000 + k for k in range(len(stamps))] and len(stamps) > 50_000


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_every_compression_reads_back_as_mcaps_own_reader_reads_it(tmp_path, compression):
    path = tmp_path / "run.mcap"
    bag = rb.BagWriter(str(path), chunk_size=4096, compression=compression)
    bag.add_topic("/fivebar/joint_states", "sensor_msgs/msg/JointState")
    bag.add_topic("/fivebar/other", "sensor_msgs/msg/JointState")
    for k in range(300):
        bag.write("/fivebar/joint_states" if k % 3 else "/fivebar/other", 5_000 + k, 7_000 + k,
                  serialize_message(_joint_state(k)))
    bag.close()
    with open(path, "rb") as fh:
        theirs = [(c.topic, m.log_time, m.publish_time, m.data)
                  for _, c, m in make_reader(fh).iter_messages(log_time_order=False)]
    ours = list(rb.read_bag(str(path)).messages())
    assert len(ours) == 300 and ours == theirs


def test_a_file_cut_off_mid_chunk_is_read_to_its_last_complete_chunk(tmp_path):
    """What a kill -9 leaves: the chunks written so far, then part of one (here: the bytes
    of a closed file cut in the middle of its last chunk)."""
    full = tmp_path / "full.mcap"
    _write(full, 400, chunk_size=4096)
    with open(full, "rb") as fh:
        summary = make_reader(fh).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    last = chunks[-1]
    cut = tmp_path / "cut.mcap"
    data = full.read_bytes()
    cut.write_bytes(data[:last.chunk_start_offset + last.chunk_length // 2])
    rec = rb.read_bag(str(cut))
    assert not rec.complete and rec.error
    msgs = list(rec.messages())
    # every message of the complete chunks, in order, and nothing of the cut one
    with open(full, "rb") as fh:
        everything = [(m.log_time, m.data) for _, _, m in make_reader(fh).iter_messages(log_time_order=False)]
    assert len(msgs) == len(everything) - _messages_in(full, last)
    assert [(m[1], m[3]) for m in msgs] == everything[:len(msgs)]
    assert rec.run_info() == {"robot": "fivebar", "duration": "1.5"}


def _messages_in(path, chunk_index):
    from mcap.records import Chunk, Message
    from mcap.stream_reader import breakup_chunk
    from mcap.data_stream import ReadDataStream
    with open(path, "rb") as fh:
        fh.seek(chunk_index.chunk_start_offset + 1 + 8)
        chunk = Chunk.read(ReadDataStream(fh))
    return sum(isinstance(r, Message) for r in breakup_chunk(chunk))


def test_memory_bag_reads_back_like_a_file():
    bag = rb.MemoryBag({"robot": "fivebar"})
    bag.add_topic("/fivebar/joint_states", "sensor_msgs/msg/JointState")
    bag.write("/fivebar/joint_states", 1, 2, b"\x00\x01\x00\x00")
    bag.add_metadata(rb.OUTCOME_METADATA, {"status": "ok"})
    rec = bag.recording()
    assert list(rec.messages()) == [("/fivebar/joint_states", 1, 2, b"\x00\x01\x00\x00")]
    assert rec.run_info() == {"robot": "fivebar"} and rec.outcome() == {"status": "ok"}
