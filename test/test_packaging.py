"""The colcon layout: every package has a valid package.xml (an invalid one makes
colcon silently build a plain Python package, ENVIRONMENT.md), a resource marker,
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
    assert {"robot_models", "pose_control", "hw_bridge", "fivebar_control", "hexapod_control"} <= set(PACKAGES)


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
