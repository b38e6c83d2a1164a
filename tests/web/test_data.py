"""The page's rows of a recording read back what was recorded: a simulate folder's arrays (here) and a
telemetry database (tests/web/test_page.py, through the browser)."""

from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from cabletrack.cli.main import app
from cabletrack.geometry.transforms import R_from_quat_xyzw
from cabletrack.web.data import HistoryError, load_history


@pytest.mark.timeout(120)
def test_a_simulate_folder_reads_back_its_arrays(tmp_path):
    out = tmp_path / "day"
    r = CliRunner().invoke(app, ["simulate", "--plant", "mosaic-30m", "--date", "2026-06-21", "--start", "13:00",
                                 "--hours", "0.1", "--step", "60s", "--kinematics", "straight", "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    h, plant = load_history(out, shapes=False)
    a = np.load(out / "arrays_closed.npz")
    n = len(a["t_s"])
    assert len(h["t"]) == n and plant.name == "mosaic-30m"
    t = pd.to_datetime(a["times_utc"].astype(str), utc=True)
    assert np.allclose(h["t"], [x.timestamp() for x in t])
    track = (a["mode"] == "track") & ~a["rate_limited"]
    for k in range(n):
        assert (h["position_error_m"][k] is None) == (not track[k])
        if track[k]:
            assert abs(h["position_error_m"][k] - a["position_error_m"][k]) < 1e-6
        p = np.array(h["truth"][k])
        assert np.allclose(p[:3], a["true_center_m"][k], atol=1e-6)
        assert np.allclose(R_from_quat_xyzw(p[3:])[:, 2], a["true_axis"][k] / np.linalg.norm(a["true_axis"][k]), atol=1e-5)
    assert np.allclose(h["tensions_n"], a["tensions_n"], atol=0.051)
    assert np.allclose(h["wind_m_s"], np.linalg.norm(a["wind_m_s"], axis=1), atol=5e-4)
    summary = json.loads((out / "summary.json").read_text())
    rows = dict(next(t for t in h["tables"] if t["title"] == "Figures (closed loop)")["rows"])
    assert float(rows["position_error_p95_m"]) == pytest.approx(summary["position_error_p95_m"], rel=1e-5)
    # the report is the page in one file: nothing it loads comes from elsewhere
    html = (out / "report.html").read_text()
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html)
    assert 'id="ct-data"' in html and 'id="ct-three"' in html


def test_what_is_not_a_recording_is_a_clear_error(tmp_path):
    with pytest.raises(HistoryError, match="no such file or folder"):
        load_history(tmp_path / "nope.db")
    (tmp_path / "x.db").write_text("not sqlite")
    with pytest.raises(HistoryError, match="not a cabletrack telemetry database"):
        load_history(tmp_path / "x.db")
    r = CliRunner().invoke(app, ["view", str(tmp_path / "nope.db")])
    assert r.exit_code != 0 and "no such file or folder" in r.output and "Traceback" not in r.output
