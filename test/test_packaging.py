"""The colcon layout: every package has a valid package.xml (an invalid one makes
colcon silently build a plain Python package, without the ament hooks), a resource marker,
and setup.cfg putting scripts in lib/<pkg>."""
import configparser
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = sorted(p.parent.name for p in (ROOT / "src").glob("*/package.xml"))
EMAIL = re.compile(r"^[^@\s]+@[^@\s]+\.[a-zA-Z]{2,}$")


def test_all_packages_found():
    assert {"robot_models", "ros_plumbing", "pose_control", "hw_bridge", "stack_bringup", "fivebar_control",
            "hexapod_control"} <= set(PACKAGES)


@pytest.mark.parametrize("pkg", PACKAGES)
def test_package_xml_valid(pkg):
    root = ET.parse(ROOT / "src" / pkg / "package.xml").getroot()
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == pkg
    assert re.fullmatch(r"\d+\.\d+\.\d+", root.findtext("version"))
    maint = root.find("maintainer")
    assert maint is not None and EMAIL.match(maint.get("email", "")), "maintainer e-mail must be valid"
    assert root.findtext("license")
    assert root.find("export").findtext("build_type") == "ament_python"


@pytest.mark.parametrize("pkg", PACKAGES)
def test_resource_and_setup_cfg(pkg):
    assert (ROOT / "src" / pkg / "resource" / pkg).is_file()
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "src" / pkg / "setup.cfg")
    assert cfg["install"]["install_scripts"] == f"$base/lib/{pkg}"
    assert cfg["develop"]["script_dir"] == f"$base/lib/{pkg}"
    assert (ROOT / "src" / pkg / "setup.py").is_file()


def _imported_packages(pkg: str) -> dict[str, set[str]]:
    """Project packages imported by ``pkg``'s own modules (not its tests): name -> files."""
    found: dict[str, set[str]] = {}
    pattern = re.compile(r"^\s*(?:from|import)\s+([A-Za-z_][A-Za-z0-9_]*)", re.M)
    for path in (ROOT / "src" / pkg).rglob("*.py"):
        rel = path.relative_to(ROOT / "src" / pkg)
        if rel.parts[0] in ("test", "build") or path.name == "setup.py":
            continue
        for name in pattern.findall(path.read_text()):
            if name in PACKAGES and name != pkg:
                found.setdefault(name, set()).add(str(rel))
    return found


def _declared(pkg: str) -> set[str]:
    root = ET.parse(ROOT / "src" / pkg / "package.xml").getroot()
    return {e.text for tag in ("depend", "exec_depend") for e in root.findall(tag)}


@pytest.mark.parametrize("pkg", PACKAGES)
def test_every_imported_project_package_is_declared(pkg):
    missing = {name: sorted(files) for name, files in _imported_packages(pkg).items()
               if name not in _declared(pkg)}
    assert not missing, f"{pkg} imports packages its package.xml does not declare: {missing}"


def test_the_package_dependencies_have_no_cycle():
    graph = {pkg: set(_imported_packages(pkg)) | (_declared(pkg) & set(PACKAGES)) for pkg in PACKAGES}
    done, stack = set(), []

    def visit(p):
        if p in stack:
            raise AssertionError("package cycle: " + " -> ".join(stack[stack.index(p):] + [p]))
        if p in done:
            return
        stack.append(p)
        for q in sorted(graph[p]):
            visit(q)
        stack.pop()
        done.add(p)

    for pkg in PACKAGES:
        visit(pkg)


def test_the_maths_package_imports_no_ros():
    pattern = re.compile(r"^\s*(?:from|import)\s+(rclpy|[a-z_]+_msgs|std_srvs)\b", re.M)
    offenders = [str(p.relative_to(ROOT)) for p in (ROOT / "src" / "robot_models" / "robot_models").rglob("*.py")
                 if pattern.search(p.read_text())]
    assert not offenders, f"robot_models must stay ROS-free: {offenders}"
