"""ros_plumbing.parameters and node_main in one process: a running node refuses every
parameter change it would not apply, with the reason, and judges a change of its live
parameters as a whole; the start-up-only parameters are read-only; a configuration
error is attributed to the node that raised it."""
import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from ros_plumbing import parameters as params  # noqa: E402
from ros_plumbing.node_main import NodeConfigError, _node_name, node_being_built  # noqa: E402
from ros_plumbing.schema import Param, declare_parameters  # noqa: E402


def test_a_running_node_refuses_a_change_it_would_not_apply(node):
    declare_parameters(node, (params.MODE, params.QOS_RELIABLE,
                              params.description_array("start_up_gain", "A gain read at start-up only."),
                              Param("live_one", 1.0, "A parameter the node applies live.")))
    params.refuse_live_changes(node, live=("live_one",))
    res = node.set_parameters([Parameter("start_up_gain", value=[1000.0, 1000.0])])[0]
    assert not res.successful
    assert res.reason == "parameter start_up_gain is read at start-up only: restart the node to change it"
    assert node.get_parameter_or("start_up_gain").value is None          # still unset
    # read-only (the timing mode can never change in a running node): rclpy's own refusal
    res = node.set_parameters([Parameter("mode", value="lockstep")])[0]
    assert not res.successful and "read-only" in res.reason
    assert node.get_parameter("mode").value == "realtime"
    # an atomic change that includes a start-up-only parameter is refused as a whole
    res = node.set_parameters_atomically([Parameter("live_one", value=2.0), Parameter("start_up_gain", value=[1.0])])
    assert not res.successful and "start_up_gain" in res.reason
    assert node.get_parameter("live_one").value == 1.0
    assert node.set_parameters([Parameter("live_one", value=3.0)])[0].successful
    assert node.get_parameter("live_one").value == 3.0


def test_a_live_change_is_completed_then_judged_as_a_whole(node):
    """The node's check refuses a change with its reason (nothing of it is set) or accepts
    it; complete adds what a change implies; neither runs for a change naming a
    start-up-only parameter."""
    for name, value in (("kp", [1.0]), ("law", "pd"), ("dt", 0.001)):
        node.declare_parameter(name, value)
    seen = []

    def check(changes):
        seen.append(sorted(p.name for p in changes))
        kp = {p.name: p.value for p in changes}.get("kp", node.get_parameter("kp").value)
        return "" if min(kp) > 0 else "kp: must be positive"

    def complete(changes):
        names = {p.name for p in changes}
        if "law" in names and "kp" not in names:      # a new law brings its own gain
            return list(changes) + [Parameter("kp", value=[5.0])]
        return changes

    params.refuse_live_changes(node, live=("kp", "law"), check=check, complete=complete)
    res = node.set_parameters_atomically([Parameter("kp", value=[2.0]), Parameter("law", value="pid")])
    assert res.successful and node.get_parameter("kp").value == [2.0] and node.get_parameter("law").value == "pid"
    res = node.set_parameters_atomically([Parameter("kp", value=[-2.0]), Parameter("law", value="pd")])
    assert not res.successful and res.reason == "kp: must be positive"
    assert node.get_parameter("kp").value == [2.0] and node.get_parameter("law").value == "pid"
    assert node.set_parameters([Parameter("law", value="pd")])[0].successful
    assert node.get_parameter("kp").value == [5.0] and seen[-1] == ["kp", "law"]
    n = len(seen)
    res = node.set_parameters_atomically([Parameter("law", value="pid"), Parameter("dt", value=0.002)])
    assert not res.successful and res.reason == params.start_up_only_reason("dt") and len(seen) == n
    assert node.get_parameter("law").value == "pd" and node.get_parameter("kp").value == [5.0]


def test_start_up_parameters_are_declared_read_only(node):
    params.declare_pipeline(node, "fivebar", params.PIPELINE)
    assert node.desc.name == "fivebar" and node.realtime_priority == params.PIPELINE_PRIORITY
    for name in ("robot", "robot_description", "mode", "qos_reliable", "realtime_priority"):
        assert node.describe_parameter(name).read_only, name


class _Failing(Node):
    def __init__(self):
        super().__init__("trajectory", namespace="/fivebar")
        self._build()

    def _build(self):
        declare_parameters(self, (Param("kind", "x", "A kind.", choices=("circle",)),))


def test_a_configuration_error_is_attributed_to_its_node(node):
    with pytest.raises(NodeConfigError) as err:
        _Failing()
    built = node_being_built(err.value)
    assert isinstance(built, _Failing)
    assert _node_name(built, lambda: _Failing()) == "/fivebar/trajectory"
    built.destroy_node()
    # before Node.__init__ ran: the factory's name, never "<lambda>"
    assert node_being_built(NodeConfigError("early")) is None
    assert _node_name(None, lambda: _Failing()) == "node"
    assert _node_name(None, _Failing) == "_Failing"
