"""The environment of one host's services in a two-host static match (tests of ``compose.two-host.yaml``).

Both hosts' stacks come from the compose file (``pickbus.launch.load_graph`` with ``PICKBUS_HOST`` /
``PICKBUS_PEER``); this gives each service what a short single-team static match needs: the cell,
the team, the length, the world seed (sim), the static policy (strategy) and a referee that stays up
after its final score, so the test reads it and stops the stacks itself.

The sim runs until the test stops it, not for the match's length: these matches run in wall time
(``PICKBUS_CLOCK=realtime``, ``--speed max --pace perception``), and while the compute host is gone
(a router restarted, a link cut) perception paces no frame, so sim time runs ahead at the machine's
full speed. A sim that stopped a few sim seconds after the match's end could then be gone before the
referee is back, leaving it no truth at or past the end to give the final score by (a test that
failed that way on a slower machine: the reconnect came after the sim had stopped).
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
        env["sim"].update({"PICKBUS_SEED": str(seed), "PICKBUS_SIM_DURATION": "0"})  # until stopped
    if "strategy-blue" in env:
        env["strategy-blue"]["PICKBUS_POLICY"] = "static"
    if "referee" in env:
        env["referee"]["PICKBUS_EXIT_ON_FINAL"] = "0"
    return env
