"""What people look at: the figures of a run or sweep drawn from its files, its ``report.html``,
animations, and the comparison of runs. Nothing here computes the science: every input is read
from the files a run wrote."""

from __future__ import annotations

from fishexp.report.figures import SWEEP_METRICS, density_grid, draw, draw_sweep
from fishexp.report.run_report import write_run_report
from fishexp.report.sweep_report import write_sweep_report

__all__ = ["SWEEP_METRICS", "density_grid", "draw", "draw_sweep", "write_run_report", "write_sweep_report"]
