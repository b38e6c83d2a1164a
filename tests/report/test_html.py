"""The HTML report: self-contained, every figure an embedded PNG, the summary numbers in it."""

import base64
import re

import pandas as pd
import pytest

from cabletrack.report.html import summary_table, write_report
from cabletrack.sim.runner import run_day


@pytest.fixture(scope="module")
def runs(mosaic):
    kw = dict(step_s=60.0, start=pd.Timestamp("2026-06-21 12:00", tz="UTC"), duration_s=300, seed=3)
    return run_day(mosaic, closed_loop=True, **kw), run_day(mosaic, closed_loop=False, **kw)


def test_report_is_self_contained_with_png_figures(mosaic, runs, tmp_path):
    closed, opened = runs
    path = write_report(tmp_path / "report.html", mosaic, closed, opened)
    text = path.read_text()
    imgs = re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)", text)
    assert len(imgs) == 8  # sun, 3D, errors, measurement, histograms, cables x2, environment
    for b in imgs:
        assert base64.b64decode(b)[:8] == b"\x89PNG\r\n\x1a\n"
    assert "http://" not in text and "https://" not in text  # nothing to fetch
    assert not (tmp_path / "report.html.tmp").exists()
    p95 = closed.summary()["position_error_p95_m"] * 1e3
    assert f"{p95:.2f}" in text


def test_summary_table_marks_the_requirement():
    closed = {"position_error_p95_m": 0.012, "position_tolerance_m": 0.04, "measurement_error_p95_m": 0.02,
              "measurement_tolerance_m": 0.01}
    html = summary_table(closed, {"position_error_p95_m": 0.08})
    assert "<td class='ok'>12.00</td>" in html
    assert "<td class='bad'>20.00</td>" in html
    assert "<td>80.00</td>" in html


def test_summary_without_open_loop_has_no_open_column(runs):
    html = summary_table(runs[0].summary(), None)
    assert "open loop" not in html and "closed loop" in html
