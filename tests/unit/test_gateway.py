"""The libfranka gateway's configuration, no robot and no process: unknown keys are refused, limit
overrides only narrow the model's limits, the Panda's limits are the world's. The gateway against
franky-sim: tests/system/test_gateway.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest


def test_config_refuses_unknown_keys_and_only_narrows_limits(tmp_path: Path) -> None:
    from pickbus import errors
    from bridge.real.config import ConfigError, load_config, spec_for
    from pickbus.world.config import load_world

    assert ConfigError is errors.ConfigError   # the one error root's, not a gateway copy

    bad = Path(tmp_path) / "bad.yaml"
    bad.write_text("robot_ip: 127.0.0.1\nrobot_adress: 10.0.0.2\n")
    with pytest.raises(ConfigError, match="robot_adress"):
        load_config(bad)
    with pytest.raises(ConfigError, match="limits.velocity"):
        load_config(None, limits={"velocity": [1.0] * 7})
    with pytest.raises(ConfigError, match="model"):
        load_config(None, model="ur5")
    good = Path(tmp_path) / "good.yaml"
    good.write_text("model: fr3\nlimits:\n  velocity_limit: [1, 1, 1, 1, 9, 9, 9]\n")
    spec = spec_for(load_config(good, robot_ip="192.0.2.1"), load_world())
    assert spec.joint_names[0] == "fr3_joint1"
    assert np.allclose(spec.max_velocity, [1, 1, 1, 1, 5.26, 4.18, 5.26]), "overrides narrow, never widen"
    panda = spec_for(load_config(None), load_world())
    assert np.allclose(panda.upper, load_world().panda.joint_upper), "the Panda's limits are the world's"
