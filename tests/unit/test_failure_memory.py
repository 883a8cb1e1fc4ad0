"""The failure memory and the PLACE ladder (issue 28): no plan is tried a third time."""

from __future__ import annotations

from services.strategy.escalate import PLACE_LADDER
from services.strategy.failures import FailureMemory, Option


def _walk(mem: FailureMemory, base: tuple[int, str], fail: int) -> list[str]:
    """The rungs a placement takes when its first ``fail`` tries fail (a taken regrasp is used up)."""
    taken: list[str] = []
    for _ in range(fail + 1):
        opt = mem.choose("PLACE", base, PLACE_LADDER)
        if opt is None:
            taken.append("aside")
            break
        taken.append(opt.name)
        if len(taken) > fail:
            break
        mem.record("PLACE", (base, opt.name), "regrasp taken" if opt.name == "regrasp" else "NOT_ARRIVED", 0.0)
    return taken


def test_a_failing_placement_climbs_the_ladder_and_never_repeats_a_plan_a_third_time() -> None:
    mem = FailureMemory()
    assert _walk(mem, (5, "dynamic_1"), fail=10) == ["direct", "direct", "guarded", "guarded", "regrasp",
                                                    "regrasped", "regrasped", "aside"]
    assert mem.worst() == 2
    assert mem.spent("PLACE", (5, "dynamic_1"), PLACE_LADDER) == [o.name for o in PLACE_LADDER]


def test_the_ladder_is_per_level_and_block_and_a_success_clears_it() -> None:
    mem = FailureMemory()
    _walk(mem, (5, "dynamic_1"), fail=2)
    assert mem.choose("PLACE", (5, "dynamic_1"), PLACE_LADDER) == Option("guarded")
    assert mem.choose("PLACE", (5, "dynamic_2"), PLACE_LADDER) == Option("direct")  # another block: afresh
    assert mem.choose("PLACE", (6, "dynamic_1"), PLACE_LADDER) == Option("direct")  # another level
    mem.clear("PLACE")
    assert mem.choose("PLACE", (5, "dynamic_1"), PLACE_LADDER) == Option("direct") and mem.worst() == 0


def test_one_failure_is_retried_as_it_was() -> None:
    mem = FailureMemory()
    assert _walk(mem, (4, "static_blue_2"), fail=1) == ["direct", "direct"]
    assert [f.why for f in mem.history] == ["NOT_ARRIVED"]
