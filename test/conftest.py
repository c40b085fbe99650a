"""Fixtures shared by the tests of the whole workspace."""
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def bench_startup():
    """benchmarks/bench_startup.py as a module: its colcon build and install environment."""
    spec = importlib.util.spec_from_file_location("bench_startup", ROOT / "benchmarks" / "bench_startup.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="session")
def colcon_install(tmp_path_factory, bench_startup):
    """One ``colcon build`` of the workspace per session (benchmarks/bench_startup.py's),
    with the kernel warm-up of the five-bar only (STACK_BRINGUP_WARM=fivebar: the
    Hexapod's would double the build); the install tree."""
    install, _, why = bench_startup.colcon_build(tmp_path_factory.mktemp("ws"), warm="fivebar")
    if why:
        pytest.fail(why)
    # the build warmed the install tree (the nodes' kernels are cached beside the installed modules)
    assert list((install / "robot_models").rglob("__pycache__/*.nbi")), "the build left no numba cache"
    return install
