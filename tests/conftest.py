"""Shared fixtures: the built-in plants, the shared data folder."""

from pathlib import Path

import pytest

from cabletrack.plant import load_plant

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def mosaic():
    return load_plant("mosaic-30m")


@pytest.fixture(scope="session")
def lab():
    return load_plant("lab-1to15")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real recorded data not available: {SHARED_DATA} is absent (it lives in ../shared/data)")
    return SHARED_DATA
