"""cdpr.identification_file and control.nominal.identified_model_from_file: a `cdpr identify -o` file
read back as the controller's model, and the files that are not this plant's refused."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from cabletrack.cdpr.identification_file import identification_record, read_identification
from cabletrack.cdpr.identify import Identification, identified_model, parameter_names
from cabletrack.cli.common import _jsonable
from cabletrack.control.nominal import home_lengths, identified_model_from_file
from cabletrack.optics import trajectory


def _ident(plant, towers="rigid"):
    names, units = parameter_names(plant, towers=towers)
    n = len(names)
    x = np.zeros(n)
    m = len(plant.cables)
    x[:7 * m].reshape(m, 7)[:, :3] = np.linspace(-0.02, 0.02, 3 * m).reshape(m, 3)  # exits
    x[3:7 * m:7] = np.linspace(-0.1, 0.1, m)  # EA
    x[5:7 * m:7] = np.linspace(0.0015, -0.002, m)  # length offsets
    x[6:7 * m:7] = np.linspace(-0.002, 0.002, m)  # drums
    return Identification(names, units, x, np.diag(np.full(n, 1e-6)), np.full(n, 1e-3), np.full(n, 0.05),
                          np.zeros(0), [], {"rms_mm": 1.0})


def test_the_file_gives_the_model_it_was_written_from(tmp_path, mosaic):
    """identification_record -> JSON -> identified_model_from_file: the same estimate, and the model's
    drum commands at June's aim poses those of identified_model on the Identification itself (1e-9 m)."""
    ident = _ident(mosaic)
    f = tmp_path / "id.json"
    f.write_text(json.dumps(_jsonable(identification_record(mosaic, ident, "straight", "rigid"))))
    back = read_identification(f, mosaic)
    assert (back.kinematics, back.towers) == ("straight", "rigid")
    np.testing.assert_array_equal(back.identification.estimate, ident.estimate)
    home = home_lengths(mosaic, "straight")
    model, _ = identified_model_from_file(mosaic, f)
    direct = identified_model(mosaic, ident, kinematics="straight", home_lengths_m=home)
    aims = trajectory(mosaic, pd.date_range("2026-06-21T10:00Z", periods=3, freq="2h"))[1].T_W_R
    for T in aims:
        a, b = model.ik(T, np.zeros(3)).unstretched_lengths, direct.ik(T, np.zeros(3)).unstretched_lengths
        np.testing.assert_allclose(a, b, atol=1e-9)
    zero = Identification(ident.names, ident.units, np.zeros_like(ident.estimate), ident.covariance, ident.sigma,
                          ident.prior_sigma, ident.singular_values, [], {})
    nominal = identified_model(mosaic, zero, kinematics="straight", home_lengths_m=home)
    assert np.abs(model.ik(aims[0], np.zeros(3)).unstretched_lengths
                  - nominal.ik(aims[0], np.zeros(3)).unstretched_lengths).max() > 1e-3  # the file changed the model


def test_files_that_are_not_this_plants_are_refused(tmp_path, mosaic):
    ident = _ident(mosaic)
    good = _jsonable(identification_record(mosaic, ident, "catenary", "rigid"))
    cases = {
        "missing": (None, "cannot read"),
        "notjson": ("{", "not JSON"),
        "noparams": (json.dumps({"plant": "mosaic-30m"}), "no 'parameters'"),
        "otherplant": (json.dumps({**good, "plant": "lab-1to15"}), "not of 'mosaic-30m'"),
        "towers": (json.dumps({**good, "towers": "compliant"}), "not those of"),
        "kinematics": (json.dumps({**good, "kinematics": "rubber"}), "expected catenary or straight"),
        "nan": (json.dumps({**good, "parameters": [{**good["parameters"][0], "estimate": "x"}] + good["parameters"][1:]}),
                "without a number"),
    }
    for name, (text, says) in cases.items():
        f = tmp_path / f"{name}.json"
        if text is not None:
            f.write_text(text)
        with pytest.raises(ValueError, match=says):
            read_identification(f, mosaic)
