"""Receivers drawn per trial: reproducible draws within the stated ranges, body proportions
that fit the simulated person's limits, and the bench's option."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from executive.bench.ablation import AblationError, AblationOptions, check_resumable, config_json
from executive.config import PersonConfig
from executive.sim.receivers import (
    HEIGHT_M,
    LATERAL_M,
    STANDOFF_M,
    draw_receiver,
    receiver_config,
)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.integers(0, 2**31 - 1))
def test_a_draw_is_reproducible_in_range_and_a_valid_person(seed: int) -> None:
    d = draw_receiver(seed)
    assert d == draw_receiver(seed)
    assert HEIGHT_M[0] <= d.height_m <= HEIGHT_M[1]
    assert STANDOFF_M[0] <= d.standoff_m <= STANDOFF_M[1]
    assert LATERAL_M[0] <= d.lateral_m <= LATERAL_M[1]
    base = PersonConfig(behaviour="never_pull", pull_force=5.0)
    cfg = receiver_config(base, d)
    PersonConfig.model_validate(cfg.model_dump())  # within every field's limits
    assert cfg.behaviour == "never_pull" and cfg.pull_force == 5.0  # behaviour kept
    assert cfg.standoff == d.standoff_m and cfg.lateral == d.lateral_m
    # seated shoulders sit well below standing ones of any height in the range
    assert (cfg.shoulder_height < 0.45) == d.seated


def test_draws_spread_over_the_ranges() -> None:
    draws = [draw_receiver(s) for s in range(400)]
    heights = np.array([d.height_m for d in draws])
    assert heights.min() < 1.55 and heights.max() > 1.90
    assert 0.4 < np.mean([d.seated for d in draws]) < 0.6
    assert np.ptp([d.lateral_m for d in draws]) > 0.35


def test_the_bench_option_is_checked_and_part_of_a_runs_identity() -> None:
    with pytest.raises(AblationError, match="unknown receivers 'crowd'"):
        AblationOptions(receivers="crowd")
    fixed = config_json(AblationOptions())
    check_resumable(AblationOptions(), {k: v for k, v in fixed.items() if k != "receivers"})
    with pytest.raises(AblationError, match="receivers"):
        check_resumable(AblationOptions(receivers="random"), fixed)
