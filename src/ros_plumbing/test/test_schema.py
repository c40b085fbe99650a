"""ros_plumbing.schema: one declarative schema per node gives the declarations and their
descriptors, the start-up validation, the live set and the runtime validation of a live
change (the same validator), and the Markdown table of the node's parameters."""
import pytest

rclpy = pytest.importorskip("rclpy")
from rcl_interfaces.msg import ParameterType  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from ros_plumbing import parameters as params  # noqa: E402
from ros_plumbing.node_main import NodeConfigError  # noqa: E402
from ros_plumbing.schema import Param, check_names, declare_parameters, live_names, markdown_table  # noqa: E402


def _even(value) -> str:
    return "" if value % 2 == 0 else f"must be even, got {value}"


SCHEMA = (
    params.MODE,
    Param("rate", 2.0, "A rate [Hz].", lo=0.5, hi=10.0),
    Param("count", 4, "An even count.", lo=0, hi=100, validator=_even, live=True),
    Param("kind", "a", "A kind.", choices=("a", "b")),
    Param("limit", Parameter.Type.INTEGER, "Unset: the node's choice.", read_only=True),
    params.description_array("gain", "A gain."),
)


def _with(overrides):
    """A node with parameter overrides (as from the command line), in its own context."""
    from rclpy.node import Node
    return Node("schema_test", namespace="/fivebar", parameter_overrides=overrides)


def test_a_schema_declares_its_parameters_with_their_descriptors(node):
    values = declare_parameters(node, SCHEMA, {"rate": 3.0})
    assert values == {"mode": "realtime", "rate": 3.0, "count": 4, "kind": "a", "limit": None, "gain": []}
    types = {p.name: node.describe_parameter(p.name).type for p in SCHEMA}
    assert types == {"mode": ParameterType.PARAMETER_STRING, "rate": ParameterType.PARAMETER_DOUBLE,
                     "count": ParameterType.PARAMETER_INTEGER, "kind": ParameterType.PARAMETER_STRING,
                     "limit": ParameterType.PARAMETER_INTEGER, "gain": ParameterType.PARAMETER_DOUBLE_ARRAY}
    rate = node.describe_parameter("rate")
    assert rate.description == "A rate [Hz]." and not rate.read_only
    assert (rate.floating_point_range[0].from_value, rate.floating_point_range[0].to_value) == (0.5, 10.0)
    count = node.describe_parameter("count").integer_range[0]
    assert (count.from_value, count.to_value, count.step) == (0, 100, 1)
    kind = node.describe_parameter("kind")
    assert kind.additional_constraints == "one of: a, b" and kind.description == "A kind. One of ['a', 'b']."
    assert node.describe_parameter("limit").read_only and node.describe_parameter("mode").read_only
    assert node.describe_parameter("gain").description == "A gain. Empty: the robot description's value."
    assert live_names(SCHEMA) == ("count",)


@pytest.mark.parametrize("override, message", [
    (Parameter("rate", value=20.0), "parameter rate: "),                        # rclpy's range check
    (Parameter("rate", value="fast"), "parameter rate: "),                      # rclpy's type check
    (Parameter("count", value=3), "parameter count: must be even, got 3"),      # the validator
    (Parameter("kind", value="c"), "parameter kind: 'c' is not one of ['a', 'b']"),
    (Parameter("gain", value=[1.0, float("nan")]), "parameter gain: must be finite numbers, got [1.0, nan]"),
])
def test_a_bad_value_at_start_up_names_the_parameter(node, override, message):
    other = _with([override])
    try:
        with pytest.raises(NodeConfigError) as err:
            declare_parameters(other, SCHEMA)
        assert str(err.value).startswith(message), str(err.value)
    finally:
        other.destroy_node()


def test_a_live_change_is_judged_by_the_validator_that_judged_it_at_start_up(node):
    declare_parameters(node, SCHEMA)
    checked = []
    params.refuse_live_changes(node, check=lambda changes: checked.append(changes) or "", schema=SCHEMA)
    res = node.set_parameters([Parameter("count", value=5)])[0]
    assert not res.successful and res.reason == "parameter count: must be even, got 5"
    assert node.get_parameter("count").value == 4 and not checked     # the node's check did not run
    assert node.set_parameters([Parameter("count", value=6)])[0].successful and len(checked) == 1
    assert node.get_parameter("count").value == 6
    # live from the schema's flag; the others start-up only or read-only, as before
    res = node.set_parameters([Parameter("rate", value=4.0)])[0]
    assert not res.successful and res.reason == params.start_up_only_reason("rate")
    res = node.set_parameters([Parameter("limit", value=3)])[0]
    assert not res.successful and "read-only" in res.reason


def test_a_schema_is_consistent():
    with pytest.raises(ValueError, match="read-only and live"):
        Param("x", 1, "X.", read_only=True, live=True)
    with pytest.raises(ValueError, match="lo and hi"):
        Param("x", 1, "X.", lo=0)
    with pytest.raises(ValueError, match=r"\['mode'\]"):
        check_names(SCHEMA + (params.MODE,))
    assert params.MODE.but(description="Other.").description == "Other." and params.MODE.read_only


def test_the_markdown_table_shows_every_field():
    rows = markdown_table(SCHEMA).splitlines()
    assert rows[0] == "| Parameter | Type | Default | Range / choices | Changes | Description |"
    assert len(rows) == 2 + len(SCHEMA)
    assert rows[3] == "| `rate` | double | `2.0` | [0.5, 10] | start-up | A rate [Hz]. |"
    assert rows[4] == "| `count` | int | `4` | [0, 100] | live | An even count. |"
    assert rows[5] == "| `kind` | string | `\"a\"` | `a`, `b` | start-up | A kind. |"
    assert rows[6] == "| `limit` | int | unset |  | read-only | Unset: the node's choice. |"
    assert rows[7] == "| `gain` | double[] | `[]` |  | start-up | A gain. Empty: the robot description's value. |"
