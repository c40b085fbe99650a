"""The parameter tables of docs/PARAMETERS.md, generated from the nodes' schemas
(ros_plumbing.schema), so that the documentation cannot drift from the code:

    python -m stack_bringup.parameter_docs [--check] [FILE]

rewrites, in FILE (default docs/PARAMETERS.md), the table of each node between its markers
``<!-- parameters:<node> begin -->`` and ``<!-- parameters:<node> end -->``; with
``--check`` it changes nothing and exits 1 (naming the tables) when one differs.  It lives
here, not in ros_plumbing, because it imports every node's module.
"""
from __future__ import annotations

import argparse
import importlib
import re
import sys
from pathlib import Path

from ros_plumbing.schema import markdown_table

#: the documented nodes: marker name -> module whose PARAMETERS is the node's schema
NODES = {
    "bridge": "hw_bridge.bridge_node",
    "forward_kinematics": "pose_control.forward_kinematics_node",
    "trajectory": "pose_control.trajectory_node",
    "controller": "pose_control.controller_node",
    "record": "stack_bringup.record",
}
DEFAULT_FILE = Path(__file__).resolve().parents[3] / "docs" / "PARAMETERS.md"


def _markers(node: str) -> tuple[str, str]:
    return f"<!-- parameters:{node} begin -->", f"<!-- parameters:{node} end -->"


def tables() -> dict[str, str]:
    """Each node's Markdown table, by marker name."""
    return {node: markdown_table(importlib.import_module(module).PARAMETERS) for node, module in NODES.items()}


def render(text: str, generated: dict[str, str]) -> str:
    """``text`` with the table between each node's markers replaced by its generated one
    (ValueError when a node's markers are missing)."""
    for node, table in generated.items():
        begin, end = _markers(node)
        pattern = re.compile(re.escape(begin) + r"\n.*?" + re.escape(end), re.S)
        if not pattern.search(text):
            raise ValueError(f"no {begin} ... {end} markers")
        text = pattern.sub(lambda _: f"{begin}\n{table}{end}", text, count=1)
    return text


def stale(text: str, generated: dict[str, str]) -> list[str]:
    """The nodes whose table in ``text`` differs from the generated one."""
    return [node for node, table in generated.items()
            if render(text, {node: table}) != text]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("file", nargs="?", type=Path, default=DEFAULT_FILE)
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 when a table differs")
    args = ap.parse_args(argv)
    text = args.file.read_text()
    generated = tables()
    if args.check:
        bad = stale(text, generated)
        if bad:
            print(f"{args.file}: the parameter tables of {', '.join(bad)} differ from the schemas; run "
                  "python -m stack_bringup.parameter_docs", file=sys.stderr)
            return 1
        return 0
    new = render(text, generated)
    if new != text:
        args.file.write_text(new)
        print(f"{args.file}: rewrote the parameter tables")
    return 0


if __name__ == "__main__":
    sys.exit(main())
