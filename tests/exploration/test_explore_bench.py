"""benchmarks/bench_explore.py's arithmetic on a hand-made summary: medians with never-localised
runs counted as the duration, paired wins/ties/losses, the goals, the best lawnmower spacing."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


@pytest.fixture(scope="module")
def bench() -> Any:
    sys.path.insert(0, str(BENCH))
    try:
        import bench_explore

        yield bench_explore
    finally:
        sys.path.remove(str(BENCH))


def _row(strategy: str, seed: int, t: float, share: float, err: float, rmse: float, **kw: Any) -> dict:
    return {"explore.strategy": strategy, "seed": seed, "time_to_localize_s": t,
            "readings_near_hotspot": share, "hotspot_error_final_m": err, "map_rmse_final": rmse, **kw}


def test_medians_pairs_and_goals(bench: Any) -> None:
    rows = [
        _row("ergodic", 0, 60.0, 0.2, 0.01, 0.2), _row("ergodic", 1, 90.0, 0.3, 0.01, 0.2),
        _row("ergodic", 2, math.nan, 0.1, 0.5, 0.3),
        _row("lawnmower", 0, 300.0, 0.04, 0.02, 0.1, row_spacing_m=0.4),
        _row("lawnmower", 1, 90.0, 0.04, 0.02, 0.1, row_spacing_m=0.4),
        _row("lawnmower", 2, 400.0, 0.04, 0.02, 0.1, row_spacing_m=0.4),
        _row("static", 0, 200.0, 0.05, 0.02, 0.12), _row("static", 1, 200.0, 0.05, 0.02, 0.12),
        _row("static", 2, 200.0, 0.05, 0.02, 0.12),
    ]
    extra = [{**_row("lawnmower", s, t, 0.04, 0.02, 0.1), "explore.row_spacing": 0.5}
             for s, t in ((0, 250.0), (1, 260.0), (2, 270.0))]
    res = bench.analyse(rows, 600.0, 30.0, extra)
    e = res["strategies"]["ergodic"]
    assert e["time_to_localize_s"]["median"] == 90.0 and e["never"] == 1  # never = 600 s
    assert res["strategies"]["lawnmower"]["time_to_localize_s"]["median"] == 300.0
    assert res["paired"]["lawnmower"]["time_to_localize_s"] == (1, 1, 1)  # 60 < 300, 90 = 90, 600 > 400
    assert res["paired"]["static"]["readings_near_hotspot"] == (3, 0, 0)
    g = res["goals"]
    assert g["sooner_than_lawnmower"]["value"] == pytest.approx(0.3) and g["sooner_than_lawnmower"]["pass"]
    assert g["share_vs_static"]["value"] == pytest.approx(4.0) and g["share_vs_static"]["pass"]
    assert g["final_error_vs_static"]["pass"]
    assert g["map_rmse_vs_lawnmower"]["value"] == pytest.approx(2.0) and g["map_rmse_vs_lawnmower"]["pass"]
    assert g["localise_no_later_than_static_s"]["value"] == -110.0
    assert res["lawnmower_spacings_median_time_s"] == {"0.4 m (default)": 300.0, "0.5 m": 260.0}
    assert res["lawnmower_best"]["spacing"] == "0.5 m"
    assert res["lawnmower_best"]["ergodic_ratio"] == pytest.approx(90.0 / 260.0)
