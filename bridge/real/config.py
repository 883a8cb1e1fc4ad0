"""Gateway configuration: which robot, where, how it is controlled, and its limits.

A YAML file (``pickbus gateway --config FILE``) or the command line gives it; unknown keys are
refused (a misspelt limit must not silently fall back to a default). Limits default to the model's:
the Panda's from the challenge world (the one source of the sim's limits too), the FR3's from
Franka's datasheet values below. Any limit may be lowered (never raised) per joint in the file.
Units: rad, rad/s, rad/s^2, rad/s^3; gripper width m, force N; period s.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from bridge.interface import RobotSpec
from pickbus.errors import ConfigError  # the one root's (re-exported: callers import it from here too)
from pickbus.world.config import WorldConfig
from pickbus.kin.panda import PandaModel

__all__ = ["GatewayConfig", "ConfigError", "load_config", "spec_for", "MODELS", "CONTROL_MODES"]

MODELS = ("panda", "fr3")
CONTROL_MODES = ("joint_impedance", "cartesian_impedance")
_LIMIT_KEYS = ("joint_lower", "joint_upper", "velocity_limit", "acceleration_limit", "jerk_limit")

#: FR3 joint limits (Franka's robot and interface specifications): position, velocity, acceleration, jerk.
FR3_LIMITS: dict[str, tuple[float, ...]] = {
    "joint_lower": (-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159),
    "joint_upper": (2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159),
    "velocity_limit": (2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26),
    "acceleration_limit": (10.0,) * 7,
    "jerk_limit": (5000.0,) * 7,
}


@dataclasses.dataclass(frozen=True)
class GatewayConfig:
    """One arm behind libfranka.

    robot_ip: the robot's (or franky-sim's) address. model: ``panda`` or ``fr3`` (joint names and
    default limits). control_mode: libfranka's controller for joint-position control.
    realtime_ignore: ``RealtimeConfig.kIgnore`` (kernels without PREEMPT_RT; never on a real cell
    if avoidable). gripper: whether a Franka Hand is attached. limit_scale: fraction (0, 1] of the
    model's velocity, acceleration and jerk limits the tracker may use. limits: per-joint overrides.
    rt_priority: SCHED_FIFO priority (1-99) of the control loop (its process, or its thread with
    ``--control thread``); the bus side (intake, Zenoh, publishing) asks for half of it; 0: the
    default scheduling. Where the system does not permit it (no root / CAP_SYS_NICE) the gateway
    falls back to a lower nice value, or to the default, and logs what it got.
    external_torque: whether the robot's ``tau_ext_hat_filtered`` is an estimate of the external
    joint torques (a real Panda or FR3: yes). franky-sim fills it with the measured joint torques
    tau_J, gravity included, so a TCP force from it is not a contact force: with ``false`` the
    joint state carries no ``effort_ext`` and a contact guard runs its lag check only (its force
    threshold is dropped, counted ``guard_force_unavailable``).
    """

    robot_ip: str = "127.0.0.1"
    model: str = "panda"
    control_mode: str = "joint_impedance"
    realtime_ignore: bool = False
    gripper: bool = True
    limit_scale: float = 1.0
    limits: Mapping[str, tuple[float, ...]] = dataclasses.field(default_factory=dict)
    rt_priority: int = 80
    external_torque: bool = True

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ConfigError(f"model {self.model!r}: one of {', '.join(MODELS)}")
        if self.control_mode not in CONTROL_MODES:
            raise ConfigError(f"control_mode {self.control_mode!r}: one of {', '.join(CONTROL_MODES)}")
        if not 0 <= self.rt_priority <= 99:
            raise ConfigError(f"rt_priority {self.rt_priority}: 0 (default scheduling) to 99")
        if not 0.0 < self.limit_scale <= 1.0:
            raise ConfigError(f"limit_scale {self.limit_scale}: in (0, 1]")
        for k, v in self.limits.items():
            if k not in _LIMIT_KEYS:
                raise ConfigError(f"limits.{k}: unknown; known: {', '.join(_LIMIT_KEYS)}")
            if len(v) != 7 or not all(np.isfinite(v)):
                raise ConfigError(f"limits.{k}: 7 finite values")


def load_config(path: str | Path | None = None, **overrides: Any) -> GatewayConfig:
    """The configuration from a YAML file (optional) with ``overrides`` (None values ignored) on top."""
    data: dict[str, Any] = {}
    if path is not None:
        raw = yaml.safe_load(Path(path).read_text()) or {}
        if not isinstance(raw, dict):
            raise ConfigError(f"{path}: a mapping of settings")
        data.update(raw)
    data.update({k: v for k, v in overrides.items() if v is not None})
    known = {f.name for f in dataclasses.fields(GatewayConfig)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"unknown gateway setting(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    if "limits" in data:
        lim = data["limits"] or {}
        if not isinstance(lim, dict):
            raise ConfigError("limits: a mapping")
        data["limits"] = {k: tuple(float(x) for x in v) for k, v in lim.items()}
    return GatewayConfig(**data)


def _model_limits(cfg: GatewayConfig, world: WorldConfig) -> dict[str, np.ndarray]:
    if cfg.model == "fr3":
        base = {k: np.asarray(v, float) for k, v in FR3_LIMITS.items()}
    else:
        p = world.panda
        base = {k: np.asarray(getattr(p, k), float) for k in _LIMIT_KEYS}
    for k, v in cfg.limits.items():
        over = np.asarray(v, float)
        if k == "joint_lower":
            base[k] = np.maximum(base[k], over)   # only narrower than the model
        elif k == "joint_upper":
            base[k] = np.minimum(base[k], over)
        else:
            base[k] = np.minimum(base[k], np.abs(over))
    return base


def spec_for(cfg: GatewayConfig, world: WorldConfig, control_period_s: float = 1e-3) -> RobotSpec:
    """The arm's :class:`RobotSpec` for this configuration (libfranka runs at 1 kHz)."""
    lim = _model_limits(cfg, world)
    prefix = "fr3" if cfg.model == "fr3" else "panda"
    s = cfg.limit_scale
    return RobotSpec(
        joint_names=tuple(f"{prefix}_joint{i}" for i in range(1, 8)),
        lower=lim["joint_lower"], upper=lim["joint_upper"],
        max_velocity=lim["velocity_limit"] * s, max_acceleration=lim["acceleration_limit"] * s,
        max_jerk=lim["jerk_limit"] * s,
        gripper_max_width=world.panda.gripper.width_max, gripper_max_force=world.panda.gripper.max_force,
        control_period_s=control_period_s,
        kinematics=PandaModel.from_world(world),
        external_torque=cfg.external_torque,
    )
