"""The bringup's report comes from its recording: stack_bringup.bringup._experiment_record
reads the closed run.mcap (samples missing from the file are the report's), and says so
when it has to fall back to what it received live."""
import numpy as np
import pytest

pytest.importorskip("rclpy")
from rclpy.serialization import serialize_message  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from robot_models.description import load_description  # noqa: E402
from stack_bringup import bringup  # noqa: E402
from stack_bringup import rosbag2_mcap as rb  # noqa: E402
from stack_bringup.recorder import missing_runs  # noqa: E402

T0 = 5_000_000_000
N = 21                                   # duration 0.02 s at 1 kHz


def _row(k, n):
    """e, e_dot, tau, chi, chi_d of sample k: a distinct value per sample and field."""
    return [1e-3 * k + 1e-5 * i for i in range(5 * n)]


class LiveRecord:
    """What the bringup received live: every sample (so the file is the only one missing some)."""

    def __init__(self, desc):
        n = desc.model.n
        self.model, self.N, self.dt_ns = desc.model, N, 1_000_000
        self.cstate = np.array([_row(k, n) for k in range(N)])
        self.internal = []

    def record(self, chain=None):
        from stack_bringup.report import record_of
        return record_of(self.model, self.cstate, self.internal, chain, self.dt_ns)

    def gaps(self):
        return missing_runs(np.ones(N, dtype=bool))


def _bag(path, desc, lost):
    n = desc.model.n
    bag = rb.BagWriter(str(path), run_info={"robot": "fivebar", "controller": "pd", "duration": str((N - 1) * 1e-3)})
    bag.add_topic("/fivebar/controller_state", "std_msgs/msg/Float64MultiArray")
    for k in range(N):
        if k in lost:
            continue
        stamp = T0 + k * 1_000_000
        data = [float(stamp // 1_000_000_000), float(stamp % 1_000_000_000)] + _row(k, n)
        bag.write("/fivebar/controller_state", stamp, stamp, serialize_message(Float64MultiArray(data=data)))
    bag.close()


def test_the_report_is_computed_from_the_file_not_from_what_was_received_live(tmp_path):
    desc = load_description("fivebar")
    n = desc.model.n
    path = tmp_path / "run.mcap"
    _bag(path, desc, lost={3, 4, 5, 20})
    rec, missing, source, gaps = bringup._experiment_record(desc, LiveRecord(desc), str(path))
    assert missing == 4 and source == {"file": "run.mcap", "live_missing_samples": 0}
    assert gaps["runs"] == 1 and gaps["longest"] == 3           # up to the file's last sample (19)
    assert np.all(np.isnan(rec.chi[[3, 4, 5, 20]])) and not np.any(np.isnan(rec.chi[[0, 2, 6, 19]]))
    assert np.array_equal(rec.chi[7], _row(7, n)[3 * n:4 * n])   # the samples are the file's, in place
    assert np.array_equal(rec.chi_d[19], _row(19, n)[4 * n:5 * n])


def test_an_unreadable_recording_falls_back_to_the_live_record_and_says_so(tmp_path, capsys):
    desc = load_description("fivebar")
    bad = tmp_path / "run.mcap"
    bad.write_bytes(b"not an mcap file")
    rec, missing, source, gaps = bringup._experiment_record(desc, LiveRecord(desc), str(bad))
    assert missing == 0 and source["file"] is None and gaps["runs"] == 0
    said = capsys.readouterr()
    assert "computed from the samples received live" in said.out + said.err
    assert "not a valid MCAP file" in source["unreadable"]
    # --no-record: no file at all
    assert bringup._experiment_record(desc, LiveRecord(desc), None)[2]["file"] is None
