"""Winch drums: the drum angle for a paid-out rope length, on an ideal drum or with rope layering.

An ideal drum has one radius ``r0`` (to the rope's centre): angle = length / r0. A layered drum
winds ``n`` turns per layer; layer ``i`` (0 the first, on the drum's barrel) has the radius
``r_i = r0 + i p`` (``p`` the radial pitch: about sqrt(3)/2 d for nested layers on a grooved,
Lebus drum, d for stacked ones) and holds ``2 pi n r_i`` of rope, so the rope comes off at the
radius of the outermost layer and the length per radian changes by ``p / r0`` (mosaic-30m: 9 %)
when it crosses a layer. The transition between layers (the cross-over zones of a Lebus drum)
is taken as a step; the true radius changes over a fraction of a turn.

The rope on the drum when the cable is at its longest, ``length_max``, is the dead turns
``2 pi r0 n_dead``; paying out ``L`` (measured from exit_m, as IKResult.unstretched_lengths)
leaves ``S(L) = 2 pi r0 n_dead + length_max - L`` on it. With ``phi(S)`` the angle that winds ``S``
onto the empty drum, the drum angle of ``L`` is ``phi(S(0)) - phi(S(L))``: zero at L = 0, the same
origin as the ideal drum's ``L / r0``. The rope between the drum and exit_m is constant and left out.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class Drum:
    """One winch drum type. radius_m [m] (first layer, to the rope's centre); turns_per_layer and
    layer_pitch_m [m]: None for an ideal drum; dead_turns [1]; length_max_m [m] the longest cable."""

    radius_m: float
    length_max_m: float
    turns_per_layer: int | None = None
    layer_pitch_m: float | None = None
    dead_turns: float = 3.0

    @property
    def layered(self) -> bool:
        return self.turns_per_layer is not None

    def _layers(self):
        return self._layer_table

    @cached_property
    def _layer_table(self):
        """Per layer: radius (k,), cumulative rope (k + 1,) and angle (k + 1,) at the layers' starts
        (computed once: the controller converts lengths at every step)."""
        stored = 2 * np.pi * self.radius_m * self.dead_turns + self.length_max_m
        r, S = [], [0.0]
        while S[-1] < stored or not r:
            r.append(self.radius_m + len(r) * self.layer_pitch_m)
            S.append(S[-1] + 2 * np.pi * self.turns_per_layer * r[-1])
        r = np.array(r + [r[-1] + self.layer_pitch_m])  # one layer beyond, for lengths < 0
        S = np.array(S + [S[-1] + 2 * np.pi * self.turns_per_layer * r[-1]])
        phi = 2 * np.pi * self.turns_per_layer * np.arange(len(S))
        return r, S, phi, stored

    def _phi(self, S):
        r, Sc, phi, _ = self._layers()
        # np.clip(i, 0, len(r) - 1), in two ufunc calls (its Python overhead is most of this)
        i = np.minimum(np.maximum(np.searchsorted(Sc, S, side="right") - 1, 0), len(r) - 1)
        return phi[i] + (S - Sc[i]) / r[i]

    @cached_property
    def _phi_stored(self):
        """phi of the rope stored at L = 0 (the origin of the drum angle)."""
        return self._phi(self._layers()[3])

    def _S(self, phi_):
        r, Sc, phi, _ = self._layers()
        i = np.clip(np.searchsorted(phi, phi_, side="right") - 1, 0, len(r) - 1)
        return Sc[i] + (phi_ - phi[i]) * r[i]

    def angle_from_length(self, length_m) -> np.ndarray:
        """Drum angle [rad] (...,) for paid-out unstretched lengths (...,) [m] from exit_m."""
        L = np.asarray(length_m, dtype=float)
        if not self.layered:
            return L / self.radius_m
        stored = self._layers()[3]
        return self._phi_stored - self._phi(stored - L)

    def length_from_angle(self, angle_rad) -> np.ndarray:
        """Paid-out length [m] (...,) for drum angles (...,) [rad]: the inverse of angle_from_length."""
        a = np.asarray(angle_rad, dtype=float)
        if not self.layered:
            return a * self.radius_m
        stored = self._layers()[3]
        return stored - self._S(self._phi(stored) - a)

    def effective_radius(self, length_m) -> np.ndarray:
        """dL/d(angle) [m] (...,): the radius of the layer the rope leaves at paid-out length (...,) [m]."""
        L = np.asarray(length_m, dtype=float)
        if not self.layered:
            return np.full(L.shape, self.radius_m)
        r, Sc, _, stored = self._layers()
        i = np.clip(np.searchsorted(Sc, stored - L, side="left") - 1, 0, len(r) - 1)
        return r[i]


def drum_from_plant(plant) -> Drum:
    """The plant's drum (winch and cable tables)."""
    w = plant.winch
    return Drum(radius_m=float(w.drum_radius_m), length_max_m=float(plant.cable.length_max_m),
                turns_per_layer=w.turns_per_layer, layer_pitch_m=w.layer_pitch_m, dead_turns=float(w.dead_turns))
