"""The simulate output folder: what save_arrays writes, read_run gives back; a bad folder is named."""

import json

import numpy as np
import pandas as pd
import pytest

from cabletrack.sim.run_folder import RunFolderError, arrays_file, is_run_folder, read_run, save_arrays


class _Result:  # what save_arrays reads of a DayResult
    times = pd.date_range("2026-06-21T12:00:00Z", periods=3, freq="5s")
    arrays = {"t_s": np.array([0.0, 5.0, 10.0]), "mode": np.array(["track", "track", "stow"]),
              "true_center_m": np.arange(9.0).reshape(3, 3)}


def test_round_trip(tmp_path):
    save_arrays(arrays_file(tmp_path, "closed"), _Result())
    (tmp_path / "summary.json").write_text(json.dumps({"settings": {"plant": "mosaic-30m", "seed": 3}}))
    assert is_run_folder(tmp_path)
    run = read_run(tmp_path)
    assert run.settings == {"plant": "mosaic-30m", "seed": 3} and run.open is None
    assert list(run.closed["times_utc"]) == ["2026-06-21T12:00:00Z", "2026-06-21T12:00:05Z", "2026-06-21T12:00:10Z"]
    np.testing.assert_array_equal(run.closed["true_center_m"], _Result.arrays["true_center_m"])
    assert list(run.closed["mode"]) == ["track", "track", "stow"]


def test_missing_arrays_and_missing_settings_are_named(tmp_path):
    (tmp_path / "summary.json").write_text("{}")
    assert not is_run_folder(tmp_path)
    with pytest.raises(RunFolderError, match="arrays_closed.npz"):
        read_run(tmp_path)
    save_arrays(arrays_file(tmp_path, "closed"), _Result())
    with pytest.raises(RunFolderError, match="no 'settings'"):
        read_run(tmp_path).settings
    (tmp_path / "summary.json").write_text("[1, 2]")
    with pytest.raises(RunFolderError, match="not a JSON object"):
        read_run(tmp_path)
