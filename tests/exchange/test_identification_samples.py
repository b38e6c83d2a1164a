"""The samples file of cdpr identify: round trip and errors that name the line."""

import numpy as np
import pytest

from cabletrack.cdpr.identify import Samples
from cabletrack.exchange.identification_samples import read_samples, write_samples


def _samples(n=3, m=8, cov=True, seed=0):
    rng = np.random.default_rng(seed)
    from cabletrack.geometry import R_from_rvec

    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = R_from_rvec(rng.normal(0, 0.3, (n, 3)))
    T[:, :3, 3] = rng.normal(0, 5, (n, 3))
    c = np.tile(np.diag([1e-8] * 3 + [1e-6] * 3), (n, 1, 1)) if cov else None
    return Samples(T, rng.uniform(10, 30, (n, m)), rng.uniform(500, 9000, (n, m)), rng.uniform(10, 30, m),
                   pose_covariance=c, temperature_c=rng.uniform(0, 30, n))


def test_round_trip(tmp_path, mosaic):
    names = [c.name for c in mosaic.cables]
    s = _samples()
    path = write_samples(tmp_path / "s.jsonl", s, names, times=["2026-06-21T10:00:00Z"] * 3)
    r, times = read_samples(path, names)
    assert times == ["2026-06-21T10:00:00Z"] * 3
    for k in ("T_W_R", "lengths_m", "tensions_n", "home_lengths_m", "pose_covariance", "temperature_c"):
        assert np.allclose(getattr(r, k), getattr(s, k), rtol=0, atol=1e-12), k
    s2 = _samples(cov=False)
    s2.temperature_c = None
    r2, _ = read_samples(write_samples(tmp_path / "s2.jsonl", s2, names), names)
    assert r2.pose_covariance is None and r2.temperature_c is None


def test_errors_name_the_line(tmp_path, mosaic):
    names = [c.name for c in mosaic.cables]
    path = write_samples(tmp_path / "s.jsonl", _samples(), names)
    lines = path.read_text().splitlines()
    bad = tmp_path / "bad.jsonl"
    bad.write_text("\n".join(lines[:2] + ['{"position_m": [1, 2]}']) + "\n")
    with pytest.raises(ValueError, match="line 3"):
        read_samples(bad, names)
    with pytest.raises(ValueError, match="do not match"):
        read_samples(path, names[::-1])
    bad.write_text('{"kind": "other"}\n')
    with pytest.raises(ValueError, match="line 1"):
        read_samples(bad, names)
