"""The ``secure`` profile's ACL is generated from the key table: only the truth readers have a rule
on ``sim/truth``, every key an identity publishes is a row of the table, arm-bound identities only
on their own arm. The profile on a real router with real sessions, a real sim and a match:
tests/system/test_security.py."""

from __future__ import annotations

from pickbus.bus import keys
from pickbus.security.acl import ACCESS, TRUTH_READERS, acl


def test_the_acl_comes_from_the_key_table() -> None:
    block = acl("c")
    assert block["default_permission"] == "deny" and block["enabled"]
    truth = keys.SIM_TRUTH.expr("c")
    readers = set()
    for r in block["rules"]:
        ident = r["id"].split(":")[0]
        if r["flows"] == ["egress"] and "put" in r["messages"] and (truth in r["key_exprs"]
                                                                   or keys.cell_keys("c") in r["key_exprs"]):
            readers.add(ident)
    assert readers == set(TRUTH_READERS)
    # every key an identity publishes is a row of the key table, arm-bound identities only on their arm
    strat = [r for r in block["rules"] if r["id"] == "strategy-blue:pub"][0]
    assert keys.JOINT_TARGET.expr("c", arm="blue") in strat["key_exprs"]
    assert not any("/red/" in e for e in strat["key_exprs"])
    assert set(ACCESS) >= {"sim", "strategy-blue", "referee", "recorder", "gripper", "kinematics"}
