"""docs/PARAMETERS.md's tables are the nodes' schemas (stack_bringup.parameter_docs): the
documentation cannot drift from the parameters the nodes declare."""
import pytest

pytest.importorskip("rclpy")
from stack_bringup import parameter_docs  # noqa: E402
from ros_plumbing.schema import check_names  # noqa: E402


def test_the_parameter_tables_are_the_schemas():
    text = parameter_docs.DEFAULT_FILE.read_text()
    generated = parameter_docs.tables()
    assert set(generated) == {"bridge", "forward_kinematics", "trajectory", "controller", "record"}
    assert parameter_docs.stale(text, generated) == [], "run python -m stack_bringup.parameter_docs"
    assert parameter_docs.main(["--check", str(parameter_docs.DEFAULT_FILE)]) == 0


def test_a_table_that_differs_from_its_schema_is_found(tmp_path):
    generated = parameter_docs.tables()
    text = parameter_docs.DEFAULT_FILE.read_text()
    drifted = text.replace("| `dt` | double | `0.001` | [1e-05, 0.1] | start-up | Nominal",
                           "| `dt` | double | `0.002` | [1e-05, 0.1] | start-up | Nominal")
    assert drifted != text
    assert parameter_docs.stale(drifted, generated) == ["controller"]
    doc = tmp_path / "PARAMETERS.md"
    doc.write_text(drifted)
    assert parameter_docs.main(["--check", str(doc)]) == 1 and doc.read_text() == drifted
    assert parameter_docs.main([str(doc)]) == 0 and doc.read_text() == text     # rewritten from the schemas
    with pytest.raises(ValueError, match="parameters:bridge begin"):
        parameter_docs.render("no markers", generated)


@pytest.mark.parametrize("node", sorted(parameter_docs.NODES))
def test_every_node_declares_each_parameter_once(node):
    import importlib
    schema = importlib.import_module(parameter_docs.NODES[node]).PARAMETERS
    check_names(schema)
    assert len(schema) >= 7


def test_the_live_and_read_only_sets_come_from_the_schemas():
    from hw_bridge.bridge_node import PARAMETERS as BRIDGE
    from pose_control.controller_node import GAIN_KEYS, ControllerNode
    from pose_control.trajectory_node import PARAMETERS as TRAJECTORY, PATH_PARAMETERS
    from ros_plumbing.schema import live_names
    assert ControllerNode.LIVE_PARAMETERS == ("controller",) + tuple(f"gains.{k}" for k in GAIN_KEYS) + (
        "apply_effort_limit",)
    assert live_names(ControllerNode.PARAMETERS) == ControllerNode.LIVE_PARAMETERS
    assert all(p.read_only for p in BRIDGE) and live_names(TRAJECTORY) == PATH_PARAMETERS
