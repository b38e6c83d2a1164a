"""The self-calibration's figure (`cdpr identify --plot`): a PNG with and without the twin's truth;
a --plot that is not a .png is refused before the fit."""

import json

import numpy as np
from typer.testing import CliRunner

from cabletrack.cli.main import app
from cabletrack.report.identification_plot import fig_identification, plot_identification


def _record(truth: bool) -> dict:
    rows = []
    for c in ("a", "b"):
        for p, s in (("exit_x", 0.01), ("exit_y", 0.01), ("exit_z", 0.01), ("ea", 0.05), ("offset", 0.005),
                     ("drum", 0.001)):
            q = {"name": f"{p}[{c}]", "unit": "m" if p.startswith(("exit", "offset")) else "1",
                 "estimate": 0.5 * s, "sigma": s, "prior_sigma": 4 * s}
            if truth:
                q.update(true=0.0, error_sigmas=0.5)
            rows.append(q)
    return {"plant": "p", "kinematics": "catenary", "towers": "rigid", "parameters": rows,
            "info": {"n_samples": 10, "rms_mm": 1.0}}


def test_the_figure_has_its_panels_and_saves(tmp_path):
    for truth in (False, True):
        fig = fig_identification(_record(truth))
        titles = [ax.get_title() for ax in fig.axes]
        assert titles[:4] == ["exit points (x, y, z)", "EA", "length offsets", "drum radii"]
        assert titles[4] == "tower stiffness: not in the model"  # rigid towers
        assert titles[-1].startswith("errors in sigmas: 100%" if truth else "what the data determine: 12 of 12")
        out = plot_identification(_record(truth), tmp_path / f"id{truth}.png")
        assert out.read_bytes()[:4] == b"\x89PNG" and out.stat().st_size > 10_000


def test_identify_plot_option(tmp_path):
    r = CliRunner().invoke(app, ["cdpr", "identify", "--plant", "mosaic-30m", "--samples", str(tmp_path / "s.jsonl"),
                                 "--plot", str(tmp_path / "id.svg")])
    assert r.exit_code == 2 and "--plot" in r.output and ".png" in r.output, r.output
