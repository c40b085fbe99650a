"""stack_bringup.recorder.missing_runs: what the samples missing from a record cost."""
import numpy as np

from stack_bringup.recorder import missing_runs


def test_runs_of_missing_samples_are_counted_by_length():
    have = np.ones(300, dtype=bool)
    have[[1, 20]] = False             # two single samples
    have[5:8] = False                 # 3
    have[25:35] = False               # 10
    have[100:130] = False             # 30: a pause of ~30 ms
    have[150:290] = False             # 140
    r = missing_runs(have)
    assert r == {"runs": 6, "longest": 140, "samples": 2 + 3 + 10 + 30 + 140,
                 "histogram": {"1": 2, "2-5": 1, "6-20": 1, "21-100": 1, ">100": 1}}


def test_a_complete_record_and_an_empty_one():
    assert missing_runs(np.ones(10, dtype=bool))["runs"] == 0
    assert missing_runs(np.zeros(0, dtype=bool)) == {"runs": 0, "longest": 0, "samples": 0,
                                                     "histogram": {"1": 0, "2-5": 0, "6-20": 0, "21-100": 0, ">100": 0}}
    assert missing_runs([False, False, True])["longest"] == 2


def test_a_law_switched_mid_run_leaves_the_internal_state_out_of_the_report():
    """controller_state's internal-state columns follow the law in use (a live switch):
    the report keeps them only when every sample has the same ones."""
    from robot_models.description import load_description
    from stack_bringup.report import run_record

    model = load_description("fivebar").model
    stamps = [k * 1_000_000 for k in range(40)]
    rows = [np.zeros(10 + (2 if k < 20 else 10)) for k in range(40)]      # pid's integral, then theta_hat
    rec, missing, received = run_record(model, stamps, rows, 0.039)
    assert missing == 0 and received == 40 and "theta_hat" not in rec.internal
    rec = run_record(model, stamps, rows[20:] * 2, 0.039)[0]
    assert rec.internal["theta_hat"].shape == (4, 10)



def test_the_recorder_keeps_the_internal_state_not_the_messages_it_came_in():
    """The law's internal state of every 10th sample is kept for the run: as a copy, not a
    view of the received message's bytes (which it kept alive: ~5 MB per minute of run)."""
    import rclpy
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray

    from robot_models.description import load_description
    from stack_bringup.recorder import Recorder

    model = load_description("fivebar").model
    owned = not rclpy.ok()
    if owned:
        rclpy.init()
    try:
        rec = Recorder(model, duration=0.1, reliable=True)
        try:
            rec.t0 = 0
            for k in range(30):
                theta = [float(k)] * 10
                rec.on_state(serialize_message(Float64MultiArray(data=[0.0, k * 1e6] + [0.5] * 10 + theta)))
            assert rec.received == 30 and len(rec.internal) == 3
            assert [x.tolist() for x in rec.internal] == [[0.0] * 10, [10.0] * 10, [20.0] * 10]
            assert all(x.base is None for x in rec.internal)          # own copies, 80 bytes each
        finally:
            rec.destroy_node()
    finally:
        if owned:
            rclpy.shutdown()


def test_the_recorder_knows_how_far_behind_the_stack_it_takes_the_samples():
    """The bringup extends its bridge_state silence limit by this (realtime): a process that
    takes the stack's messages seconds late has the bridge_state late in its queue too."""
    import time

    import rclpy
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray

    from robot_models.description import load_description
    from stack_bringup.recorder import Recorder

    def sample(stamp_ns):
        return serialize_message(Float64MultiArray(data=[float(stamp_ns // 10**9), float(stamp_ns % 10**9)]
                                                   + [0.5] * 10))

    owned = not rclpy.ok()
    if owned:
        rclpy.init()
    try:
        rec = Recorder(load_description("fivebar").model, duration=10.0, reliable=False)
        try:
            now = time.time_ns()
            rec.on_state(sample(now - 2_000_000))          # on time: 2 ms after its sample
            assert rec.behind_s(time.monotonic()) < 0.5
            rec.on_state(sample(now - 4_000_000_000))      # taken 4 s after its sample
            behind = rec.behind_s(time.monotonic())
            assert 3.9 < behind < 4.5 and 3.9 < rec.lag_max_ns * 1e-9 < 4.5
            # no sample taken for over a second: the process is not behind, it receives nothing
            assert rec.behind_s(time.monotonic() + 1.5) == 0.0
            rec.on_state(sample(time.time_ns() - 1_000_000))  # caught up
            assert rec.behind_s(time.monotonic()) < 0.5 and rec.lag_max_ns * 1e-9 > 3.9
            # no stamp to place it by: counted, and neither the record nor the lag changes
            lag = rec.lag_ns
            for bad in ([float("nan"), 0.0] + [0.5] * 10, [1.0], []):
                rec.on_state(serialize_message(Float64MultiArray(data=bad)))
            assert rec.malformed == 3 and rec.lag_ns == lag
        finally:
            rec.destroy_node()
    finally:
        if owned:
            rclpy.shutdown()
