"""Which entries of an observation belong to the others: the adapter between a task and r_TE.

r_TE marginalises the policy over the others' part s of the observation o = (o\\s, s), so the
only thing the TE reward needs to know about a task is where s sits in the flattened
observation. Any gymnasium environment with a Box observation works once it names that part.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ObservationSplit:
    """The others' part s of a flattened observation of ``size`` entries, by index."""

    size: int
    others: tuple[int, ...]

    def __post_init__(self):
        if not self.others:
            raise ValueError("the others' part is empty: r_TE would always be 0")
        if min(self.others) < 0 or max(self.others) >= self.size:
            raise ValueError(f"others' indices must lie in 0..{self.size - 1}")
        if len(set(self.others)) != len(self.others):
            raise ValueError("the others' indices repeat")

    @classmethod
    def from_mask(cls, mask) -> ObservationSplit:
        """From a boolean array shaped like the observation: True where the others are."""
        flat = np.asarray(mask, bool).ravel()
        return cls(flat.size, tuple(int(i) for i in np.flatnonzero(flat)))

    @classmethod
    def leading_rows(cls, shape: tuple[int, int], ego_rows: int = 1) -> ObservationSplit:
        """A table of one row per vehicle with the ego's rows first (highway-env Kinematics)."""
        mask = np.zeros(shape, bool)
        mask[ego_rows:] = True
        return cls.from_mask(mask)

    def others_of(self, observations: np.ndarray) -> np.ndarray:
        """The others' part of flattened observations, shape (..., len(others))."""
        return np.asarray(observations)[..., list(self.others)]
