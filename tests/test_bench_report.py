"""The ablation's tables and JSON: Wilson intervals on every rate, the version and commit that
made them, and no physical rate when no session ran."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from executive.bench.cli import _show_ablation, ablation_markdown, wilson, with_intervals


def test_wilson_interval() -> None:
    assert wilson(0, 0) is None
    lo, hi = wilson(5, 10)  # type: ignore[misc]
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    assert wilson(0, 10) == [0.0, pytest.approx(0.2775, abs=1e-4)]  # not empty at 0/n
    assert wilson(10, 10) == [pytest.approx(0.7225, abs=1e-4), 1.0]
    lo, hi = wilson(1, 3)  # type: ignore[misc]
    assert 0.0 < lo < 1 / 3 < hi < 1.0


def _report(physical_n: int) -> dict[str, Any]:
    per_cat = {"mug": {"success_rate": 0.5, "successes": 1, "n": 2}}
    rows = [{"method": m, "description": m, "success_rate": 0.5, "successes": 1, "n": 2,
             "success_rate_surface": 0.5, "paper": 0.6, "per_category": per_cat}
            for m in ("A1", "A2", "A3", "B1", "B2", "LAN")]
    phys = {"success_rate": 0.0 if not physical_n else 1.0, "successes": physical_n,
            "n": physical_n, "dropped": 0, "outcomes": {"success": physical_n} if physical_n
            else {}, "episodes": [],
            "per_category": {"mug": {"success_rate": 1.0, "successes": physical_n,
                                     "n": physical_n}} if physical_n else {}}
    return {"config": {"grounder": "oracle", "grasps": "sampler", "seed": 0, "trials": 2},
            "rows": rows, "physical": phys, "failed_trials": 0, "best_choice_rate": 1.0,
            "wall_s": 1.0, "trials": []}


def test_every_rate_gets_an_interval_and_the_report_its_version() -> None:
    out = with_intervals(_report(physical_n=3))
    for row in out["rows"]:
        assert row["success_rate_ci"] == wilson(1, 2)
        assert row["success_rate_surface_ci"] == wilson(1, 2)
        assert row["per_category"]["mug"]["success_rate_ci"] == wilson(1, 2)
    assert out["physical"]["success_rate_ci"] == wilson(3, 3)
    assert out["physical"]["per_category"]["mug"]["success_rate_ci"] == wilson(3, 3)
    assert out["best_choice_rate_ci"] == wilson(2, 2)
    assert out["version"]["version"]
    text = ablation_markdown(out)
    assert "50.0% (9.5-90.5)" in text and "Wilson 95 %" in text
    assert "handover-executive " in text and '"grounder": "oracle"' in text


def test_no_physical_sessions_is_no_rate(tmp_path: Path) -> None:
    out = with_intervals(_report(physical_n=0))
    assert out["physical"]["success_rate"] is None
    assert out["physical"]["success_rate_ci"] is None
    path = tmp_path / "ablation.json"
    _show_ablation(_report(physical_n=0), path, tmp_path / "ablation.md")
    saved = json.loads(path.read_text())
    assert saved["physical"]["success_rate"] is None and saved["physical"]["n"] == 0
    assert saved["rows"][0]["success_rate_ci"] == pytest.approx(wilson(1, 2))
    assert "version" in saved and "commit" in saved["version"]
    assert "carried out in pybullet" not in (tmp_path / "ablation.md").read_text()
