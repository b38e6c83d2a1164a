"""The workspace plot: the maps' shapes and a PNG written."""

import numpy as np

from cabletrack.cdpr.workspace import workspace_maps
from cabletrack.report.workspace_plot import plot_workspace


def test_workspace_plot_writes_png(mosaic, tmp_path):
    maps = workspace_maps(mosaic, n_directions=4, z_slices=(9.0,), grid_step_m=6.0, az_step_deg=60, el_step_deg=30)
    assert maps["aim_feasible"].shape == (3, 6)
    T = np.tile(np.eye(4), (3, 1, 1))
    T[:, :3, 3] = [[0, 3, 9], [1, 3, 9], [2, 3, 9]]
    out = plot_workspace(mosaic, maps, T, np.array([True, True, False]), tmp_path / "ws.png",
                         sun_az_el_deg=np.array([[180, 60], [170, 50], [160, 40.0]]))
    assert out.stat().st_size > 1000 and out.read_bytes()[:4] == b"\x89PNG"
