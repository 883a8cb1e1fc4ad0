"""The compute-cost models (``--compute-cost``): what each charges, and bad forms refused with the valid ones."""

from __future__ import annotations

import pytest

from pickbus.bus.compute_cost import ComputeCost
from pickbus.errors import ConfigError, PickbusError


def test_the_models_parse_and_charge() -> None:
    assert ComputeCost.parse("") == ComputeCost() and ComputeCost.parse("zero").cost_s(3.0) == 0.0
    fixed = ComputeCost.parse("fixed:0.2")
    assert (fixed.kind, fixed.cost_s(0.0), fixed.cost_s(5.0), fixed.deterministic) == ("fixed", 0.2, 0.2, True)
    measured = ComputeCost.parse("measured")
    assert measured.cost_s(0.03) == pytest.approx(0.03) and not measured.deterministic
    assert ComputeCost.parse("Measured:2").cost_s(0.03) == pytest.approx(0.06)
    assert str(ComputeCost.parse(" fixed:0.50 ")) == "fixed:0.5" and str(ComputeCost()) == "zero"


@pytest.mark.parametrize("bad", ["fixed", "fixed:-1", "fixed:nan", "fixed:11", "measured:0", "measured:inf",
                                 "zero:1", "sometimes", "fixed:abc"])
def test_a_bad_model_is_refused_with_the_valid_forms(bad: str) -> None:
    with pytest.raises(ConfigError) as exc:
        ComputeCost.parse(bad)
    assert isinstance(exc.value, PickbusError)
    assert "zero, fixed:S, measured[:K]" in str(exc.value)
