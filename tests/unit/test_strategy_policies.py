"""Strategy policies are objects in one registry: the service, ``pickbus match`` and the match
bench take their choices from it, an unknown name is refused with the valid ones, and each policy
enters and resumes its own dynamic phase."""

from __future__ import annotations

import argparse
from typing import Callable

import pytest

from pickbus.cli import match as match_cli
from pickbus.cli.bench import bench_parser
from pickbus.errors import ConfigError
from services.strategy import service
from services.strategy.policies import POLICIES, make_policy
from services.strategy.states import State


def _choices(add_arguments: Callable[[argparse.ArgumentParser], None], dest: str) -> list[str]:
    p = argparse.ArgumentParser()
    add_arguments(p)
    return next(list(a.choices or ()) for a in p._actions if a.dest == dest)


def test_one_list_of_policies_everywhere() -> None:
    assert list(POLICIES) == ["static", "periodic", "predictive"]
    assert _choices(service.add_arguments, "policy") == list(POLICIES)
    assert _choices(match_cli.add_arguments, "strategy") == list(POLICIES)
    assert _choices(match_cli.add_arguments, "opponent_strategy") == list(POLICIES)
    _, bench = bench_parser("match")   # through the CLI's registry: no test imports a bench
    assert bench.parse_args([]).strategies == "static,periodic,predictive"


def test_unknown_policy_is_refused_with_the_valid_names() -> None:
    with pytest.raises(ConfigError, match="unknown policy 'greedy'; valid: static, periodic, predictive"):
        make_policy("greedy")


def test_each_policy_enters_and_resumes_its_dynamic_phase() -> None:
    static, periodic, predictive = (make_policy(n) for n in POLICIES)
    assert static.entry is None and static.resume(True)[0] == State.PARK
    assert periodic.entry == State.PERIODIC_APPROACH
    assert periodic.resume(False)[0] == periodic.resume(True)[0] == State.PERIODIC_APPROACH
    assert predictive.entry == State.OBSERVE_TURNTABLE
    assert predictive.resume(False)[0] == State.OBSERVE_TURNTABLE
    assert predictive.resume(True)[0] == State.CHOOSE_TARGET
