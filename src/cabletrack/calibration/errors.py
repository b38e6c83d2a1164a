"""The one error type of calibration: a calibration that cannot be done with the data given."""

from __future__ import annotations

from typing import Iterable

__all__ = ["CalibrationError"]


class CalibrationError(ValueError):
    """A calibration (intrinsic, network, datum) that cannot be done with the data given; the message says why.

    ``unplaced`` names the cameras a network calibration could not place (empty otherwise). A
    ValueError, so callers that catch bad input in general catch it too.
    """

    def __init__(self, message: str = "", unplaced: Iterable[str] = ()):
        super().__init__(message)
        self.unplaced = list(unplaced)
