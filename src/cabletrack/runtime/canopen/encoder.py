"""A winch's position encoder through its drum: counts <-> drum angle <-> rope paid out.

The master (set-points, limits, feedback) and the twin's drive nodes (positions from the twin's drum
angles) convert through this one class, so both see the same layered drum (cdpr.drum.Drum).
"""

from __future__ import annotations

import math

import numpy as np

from cabletrack.cdpr.drum import drum_from_plant


class DrumEncoder:
    """counts_per_rev [1] on the drum's shaft; ``drum`` the plant's (layers and all)."""

    def __init__(self, plant, counts_per_rev: int):
        self.drum = drum_from_plant(plant)
        self.counts_per_rev = int(counts_per_rev)
        # per metre of rope at the outermost layer in use (the shortest cable leaves the most rope on
        # the drum): a speed limit in counts/s from it never lets the rope run over the winch's limit
        r_out = float(self.drum.effective_radius(plant.cable.length_min_m))
        self.counts_per_m_outer = self.counts_per_rev / (2 * math.pi * r_out)

    def counts_of_angle(self, angle_rad):
        """Encoder counts [1] (float, ...) of drum angles [rad] (...)."""
        return np.asarray(angle_rad, float) * (self.counts_per_rev / (2 * math.pi))

    def angle_of_counts(self, counts):
        """Drum angles [rad] (...) of encoder counts (...)."""
        return np.asarray(counts, float) * (2 * math.pi / self.counts_per_rev)

    def counts_of_length(self, length_m):
        """Encoder counts [1] (float, ...) of paid-out lengths [m] (...)."""
        return self.counts_of_angle(self.drum.angle_from_length(length_m))

    def length_of_counts(self, counts):
        """Paid-out lengths [m] (...) of encoder counts (...): the inverse of counts_of_length."""
        return self.drum.length_from_angle(self.angle_of_counts(counts))
