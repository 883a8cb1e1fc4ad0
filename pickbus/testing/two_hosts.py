"""The environment of one host's services in a two-host static match (tests of ``compose.two-host.yaml``).

Both hosts' stacks come from the compose file (``pickbus.launch.load_graph`` with ``PICKBUS_HOST`` /
``PICKBUS_PEER``); this gives each service what a short single-team static match needs: the cell,
the team, the length, the world seed (sim), the static policy (strategy) and a referee that stays up
after its final score, so the test reads it and stops the stacks itself.
"""

from __future__ import annotations

__all__ = ["static_match_env"]


def static_match_env(names: list[str], *, cell: str, seed: int, duration_s: float,
                     shared_memory: bool = True) -> dict[str, dict[str, str]]:
    """service -> its environment. ``shared_memory`` False: this host's router passes every byte
    over the link to the other host (as two machines do), not loopback shared memory."""
    env = {n: {"PICKBUS_CELL": cell, "PICKBUS_TEAMS": "blue", "PICKBUS_DURATION": str(duration_s)} for n in names}
    if not shared_memory and "router" in env:
        env["router"]["PICKBUS_SHARED_MEMORY"] = "0"
    if "sim" in env:
        env["sim"].update({"PICKBUS_SEED": str(seed), "PICKBUS_SIM_DURATION": str(duration_s + 5.0)})
    if "strategy-blue" in env:
        env["strategy-blue"]["PICKBUS_POLICY"] = "static"
    if "referee" in env:
        env["referee"]["PICKBUS_EXIT_ON_FINAL"] = "0"
    return env
