"""Robot descriptions: one YAML file per robot is the single source of its parameters.

``load_description("fivebar")`` reads ``robot_models/robots/fivebar.yaml``; a path to
another YAML file of the same schema works too, and ``overrides`` (a nested dict)
replaces individual keys, e.g. ``{"controllers": {"pd": {"kp": [600, 600]}}}``.
Every key is validated; an error names the key.
"""
from __future__ import annotations

import copy
import importlib
import math
import os
from dataclasses import dataclass, field
from importlib import resources

import numpy as np
import yaml

from .base import ConfigError, RobotModel
from .simulation.signal_chain import ActuatorSpec, DaqSpec, SignalChain

_TOP_KEYS = {"robot", "model", "kinematics", "actuators", "daq", "signal_processing",
             "simulation", "trajectory", "controllers", "geometry", "inertia", "protection",
              "motion_limits"}


#: robot name -> "module:Class" of its model, imported only when that robot is loaded
MODELS = {
    "fivebar": "robot_models.fivebar:FiveBar",
    "hexapod": "robot_models.hexapod:Hexapod",
    "serial2r": "robot_models.serial_arms:Serial2R",
    "teachbot": "robot_models.serial_arms:Teachbot",
}


def model_class(name) -> type[RobotModel]:
    """The model class of robot ``name`` (from :data:`MODELS`); ConfigError for an unknown one."""
    if name not in MODELS:
        raise ConfigError(f"robot: {name!r} has no model implementation (known robots: {sorted(MODELS)})")
    module, cls = MODELS[name].split(":")
    return getattr(importlib.import_module(module), cls)


def available_robots() -> list[str]:
    names = []
    for entry in resources.files("robot_models.robots").iterdir():
        if entry.name.endswith(".yaml"):
            names.append(entry.name[:-5])
    return sorted(names)


def deep_update(base: dict, overrides: dict | None) -> dict:
    out = copy.deepcopy(base)
    for k, v in (overrides or {}).items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_update(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def read_yaml(name_or_path: str) -> dict:
    if os.sep in name_or_path or name_or_path.endswith((".yaml", ".yml")):
        path = name_or_path
        if not os.path.isfile(path):
            raise ConfigError(f"robot description file not found: {path}")
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    else:
        try:
            text = resources.files("robot_models.robots").joinpath(f"{name_or_path}.yaml").read_text()
        except FileNotFoundError:
            raise ConfigError(f"robot: unknown robot {name_or_path!r}; available: {available_robots()}") from None
        data = yaml.safe_load(text)
    if not isinstance(data, dict):
        raise ConfigError(f"robot description {name_or_path!r}: top level must be a mapping")
    return data


@dataclass
class RobotDescription:
    """A robot's model, signal chain and default settings, all validated."""

    name: str
    model: RobotModel
    chain: SignalChain | None
    gains: dict
    simulation: dict
    trajectory: dict
    velocity_filter_hz: float
    joint_limits: tuple[np.ndarray, np.ndarray] | None
    raw: dict = field(repr=False, default_factory=dict)
    protection: "Protection | None" = None
    motion_limits: "MotionLimits | None" = None

    def gains_for(self, controller: str) -> dict:
        if controller not in self.gains:
            raise ConfigError(f"controllers.{controller}: no gains for this robot "
                              f"(have {sorted(self.gains)})")
        return copy.deepcopy(self.gains[controller])

    @property
    def initial_q(self) -> np.ndarray:
        return np.asarray(self.simulation.get("initial_q", self.model.home()), dtype=float)


def _vec(value, n, where):
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected {n} numbers, got {value!r}") from None
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: expected {n} finite numbers, got {value!r}")
    return arr


@dataclass(frozen=True)
class Protection:
    """The ``protection`` section: the mechanism's limits the bridge enforces by itself
    (hw_bridge.protection), whatever the controller commands.  Arrays are (n,), in the
    joints' units (rad or m, /s); ``singularity_guard`` None: no singularity check."""

    velocity_limit: np.ndarray
    position_margin: np.ndarray
    singularity_guard: float | None
    brake: str                      # "damping" (-brake_damping q_dot + gravity, saturated) or "zero"
    brake_damping: np.ndarray | None
    rest_velocity: np.ndarray
    brake_time: float
    hold: bool = False              # at rest, keep the brake on (gravity) instead of zero output


_PROTECTION_KEYS = {"velocity_limit", "position_margin", "singularity_guard", "brake", "brake_damping",
                    "rest_velocity", "brake_time", "hold"}


def _protection(p, n: int) -> Protection:
    if not isinstance(p, dict):
        raise ConfigError(f"protection: must be a mapping, got {p!r}")
    unknown = set(p) - _PROTECTION_KEYS
    if unknown:
        raise ConfigError(f"protection: unknown keys {sorted(unknown)} (expected {sorted(_PROTECTION_KEYS)})")

    def positive(key, required=True, allow_zero=False):
        if key not in p:
            if required:
                raise ConfigError(f"protection.{key}: missing")
            return None
        a = _vec(p[key], n, f"protection.{key}")
        if np.any(a < 0) or (not allow_zero and np.any(a == 0)):
            raise ConfigError(f"protection.{key}: must be {'>= 0' if allow_zero else '> 0'}, got {p[key]!r}")
        return a

    guard = p.get("singularity_guard")
    if guard is not None and not (isinstance(guard, (int, float)) and 0.0 < guard < 1.0):
        raise ConfigError(f"protection.singularity_guard: must be in (0, 1), got {guard!r}")
    brake = p.get("brake", "damping")
    if brake not in ("damping", "zero"):
        raise ConfigError(f"protection.brake: must be 'damping' or 'zero', got {brake!r}")
    damping = positive("brake_damping", required=brake == "damping")
    brake_time = p.get("brake_time", 0.5)
    if not (isinstance(brake_time, (int, float)) and 0.0 < brake_time <= 10.0):
        raise ConfigError(f"protection.brake_time: must be in (0, 10] s, got {brake_time!r}")
    hold = p.get("hold", False)
    if not isinstance(hold, bool) or (hold and brake != "damping"):
        raise ConfigError(f"protection.hold: must be true or false (true needs brake: damping), got {hold!r}")
    return Protection(velocity_limit=positive("velocity_limit"), position_margin=positive("position_margin",
                      allow_zero=True), singularity_guard=None if guard is None else float(guard), brake=brake,
                      brake_damping=damping, rest_velocity=positive("rest_velocity"), brake_time=float(brake_time),
                      hold=hold)


@dataclass(frozen=True)
class MotionLimits:
    """The ``motion_limits`` section: the largest speed and acceleration of each pose
    coordinate (m or rad, /s, /s^2) for motions planned at run time (the trajectory
    node's goals and its hold stop, pose_control.replan).  Both arrays (n,), > 0."""

    velocity: np.ndarray
    acceleration: np.ndarray


def _motion_limits(p, n: int) -> MotionLimits:
    if not isinstance(p, dict) or set(p) != {"velocity", "acceleration"}:
        raise ConfigError(f"motion_limits: must be a mapping with velocity and acceleration, got {p!r}")
    out = {}
    for key in ("velocity", "acceleration"):
        a = _vec(p[key], n, f"motion_limits.{key}")
        if np.any(a <= 0):
            raise ConfigError(f"motion_limits.{key}: must be > 0 for every pose coordinate, got {p[key]!r}")
        out[key] = a
    return MotionLimits(**out)


def load_description(name_or_path: str = "fivebar", overrides: dict | None = None) -> RobotDescription:
    data = deep_update(read_yaml(name_or_path), overrides)
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ConfigError(f"robot description: unknown top-level keys {sorted(unknown)}")
    name = data.get("robot")
    model = model_class(name).from_config(data)
    n = model.n

    chain = None
    if "actuators" in data:
        acts = data["actuators"]
        if not isinstance(acts, list) or len(acts) != n:
            raise ConfigError(f"actuators: expected a list of {n} axes, got {acts!r}")
        specs = [ActuatorSpec.from_dict(dict(a), f"actuators[{i}]") for i, a in enumerate(acts)]
        for i, (s, jn) in enumerate(zip(specs, model.joint_names)):
            if s.joint != jn:
                raise ConfigError(f"actuators[{i}].joint: expected {jn!r} (joint order), got {s.joint!r}")
        chain = SignalChain(specs, DaqSpec.from_dict(data.get("daq")))

    sp = dict(data.get("signal_processing", {}))
    vf = float(sp.get("velocity_filter_hz", 0.0))
    if not math.isfinite(vf) or vf < 0:
        raise ConfigError("signal_processing.velocity_filter_hz: must be >= 0")

    sim = dict(data.get("simulation", {}))
    substeps = sim.get("substeps", 2)
    if not isinstance(substeps, int) or substeps < 1:
        raise ConfigError(f"simulation.substeps: must be an integer >= 1, got {substeps!r}")
    smooth = float(sim.get("coulomb_smoothing", 0.0))
    if not math.isfinite(smooth) or smooth < 0:
        raise ConfigError("simulation.coulomb_smoothing: must be >= 0")
    if "initial_q" in sim:
        sim["initial_q"] = _vec(sim["initial_q"], n, "simulation.initial_q")

    limits = None
    jl = (data.get("kinematics") or {}).get("joint_limits")
    if jl is not None:
        lo = _vec(jl.get("lower"), n, "kinematics.joint_limits.lower")
        hi = _vec(jl.get("upper"), n, "kinematics.joint_limits.upper")
        if np.any(lo >= hi):
            raise ConfigError("kinematics.joint_limits: lower must be < upper for every joint")
        limits = (lo, hi)
        model.joint_limits = limits

    protection = None if data.get("protection") is None else _protection(data["protection"], n)

    limits_of_motion = None if data.get("motion_limits") is None else _motion_limits(data["motion_limits"], n)

    gains = data.get("controllers") or {}
    if not isinstance(gains, dict):
        raise ConfigError("controllers: must be a mapping controller -> gains")
    return RobotDescription(name=name, model=model, chain=chain, gains=gains, simulation=sim,
                            trajectory=dict(data.get("trajectory") or {}),
                            velocity_filter_hz=vf, joint_limits=limits, raw=data, protection=protection,
                            motion_limits=limits_of_motion)
