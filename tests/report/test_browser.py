"""report.html in a real browser: headless Chromium renders the page (not blank) and the rendered
document shows the headline metrics. Skipped when no Chromium is installed (``.ci/run`` installs
Debian's ``chromium`` where ``apt-get`` is available)."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from fishexp.report.formatting import format_value, headline_rows
from tests.report.test_report import runs  # noqa: F401  (the fixture)

BROWSER = next((b for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None)
pytestmark = pytest.mark.skipif(BROWSER is None, reason="no Chromium found (apt-get install chromium)")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--hide-scrollbars"]


def _chromium(args: list[str], profile: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(BROWSER), *FLAGS, f"--user-data-dir={profile}", *args],
                          capture_output=True, text=True, timeout=120)


def test_chromium_renders_the_report_with_its_headline_metrics(runs: tuple[Path, Path],  # noqa: F811
                                                               tmp_path: Path) -> None:
    from PIL import Image

    run = runs[0]
    url = (run / "report.html").resolve().as_uri()
    shot = tmp_path / "report.png"
    _chromium(["--window-size=1200,900", f"--screenshot={shot}", url], tmp_path / "p1")
    assert shot.is_file()
    pixels = np.asarray(Image.open(shot).convert("L"), dtype=float)
    assert pixels.std() > 10 and (pixels < 128).mean() > 0.01  # text and figures, not a blank page
    dom = _chromium(["--dump-dom", url], tmp_path / "p2").stdout
    metrics = json.loads((run / "metrics.json").read_text())
    for key, value in headline_rows(metrics):
        assert key in dom and format_value(value) in dom
