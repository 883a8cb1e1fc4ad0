"""``PICKBUS_SHARED_MEMORY``: Zenoh's shared-memory transport on by default, off with ``0`` (a two-host
cell emulated on one machine: the router-to-router link must carry every byte)."""

from __future__ import annotations

import json

import pytest
import zenoh

from pickbus.bus.config import BusConfig


@pytest.mark.parametrize("value, on", [(None, True), ("1", True), ("0", False), ("off", False), ("False", False)])
def test_shared_memory_follows_the_environment(monkeypatch: pytest.MonkeyPatch, value: str | None, on: bool) -> None:
    if value is None:
        monkeypatch.delenv("PICKBUS_SHARED_MEMORY", raising=False)
    else:
        monkeypatch.setenv("PICKBUS_SHARED_MEMORY", value)
    cfg = BusConfig(mode="router", listen=("tcp/127.0.0.1:7447",))
    assert cfg.shared_memory is on
    conf = zenoh.Config.from_json5(cfg.zenoh_json())
    assert json.loads(conf.get_json("transport/shared_memory"))["enabled"] is on


def test_shared_memory_off_keeps_the_security_settings(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PICKBUS_SHARED_MEMORY", "0")
    conf = json.loads(BusConfig(user="u", password="p").zenoh_json())
    assert conf["transport"] == {"auth": {"usrpwd": {"user": "u", "password": "p"}}, "shared_memory": {"enabled": False}}
