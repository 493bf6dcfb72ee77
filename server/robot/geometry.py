"""Metres to grid cells and back: the region of a robot study and the game's 11 x 5 grid.

The region's own coordinates are ``lateral`` (0 at column 0's side, ``width_m`` at column 4's)
and ``long`` (0 on the robot's start line, ``length_m`` on the participant's). Row 0 (the
robot's start row, P2's in agents.rules) is at ``long`` 0; row 10 (the participant's) at the far
end; the finish line is the middle row 5. Positions come in the protocol's frame, turned into
the region's coordinates by its origin and heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agents.rules import COLUMNS, MIDDLE_ROW, ROWS
from study_protocol.schema import Region


@dataclass(frozen=True)
class Cell:
    column: int
    row: int


@dataclass(frozen=True)
class Grid:
    region: Region

    @property
    def column_m(self) -> float:
        return self.region.width_m / COLUMNS

    @property
    def row_m(self) -> float:
        return self.region.length_m / ROWS

    def _axes(self) -> tuple[float, float, float, float]:
        h = math.radians(self.region.heading_deg)
        # the long axis, and the lateral one: the long axis turned 90 degrees clockwise
        return math.cos(h), math.sin(h), math.sin(h), -math.cos(h)

    def to_region(self, x: float, y: float) -> tuple[float, float]:
        """(lateral, long) metres of a point in the protocol's frame."""
        lx, ly, sx, sy = self._axes()
        dx, dy = x - self.region.origin_m[0], y - self.region.origin_m[1]
        return dx * sx + dy * sy, dx * lx + dy * ly

    def to_frame(self, lateral: float, long: float) -> tuple[float, float]:
        """The point in the protocol's frame of (lateral, long) region metres."""
        lx, ly, sx, sy = self._axes()
        ox, oy = self.region.origin_m
        return ox + lateral * sx + long * lx, oy + lateral * sy + long * ly

    def outside_by(self, lateral: float, long: float) -> float:
        """How far (metres) a point lies outside the region (0 inside)."""
        dx = max(-lateral, lateral - self.region.width_m, 0.0)
        dy = max(-long, long - self.region.length_m, 0.0)
        return math.hypot(dx, dy)

    def inside(self, lateral: float, long: float) -> bool:
        return self.outside_by(lateral, long) <= self.region.tolerance_m

    def cell(self, lateral: float, long: float) -> Cell:
        """The grid cell of a point (a point within the tolerance outside: the nearest cell)."""
        column = min(max(math.floor(lateral / self.column_m), 0), COLUMNS - 1)
        row = min(max(math.floor(long / self.row_m), 0), ROWS - 1)
        return Cell(column, row)

    def centre(self, column: int, row: int) -> tuple[float, float]:
        """(lateral, long) of a cell's centre."""
        return (column + 0.5) * self.column_m, (row + 0.5) * self.row_m

    @staticmethod
    def ideal_human_row(step: int) -> int:
        """The participant's row the policy is given at the robot's step: level with the
        robot (mirrored about the finish line), whatever the tracker says (paper § 5.3)."""
        return ROWS - 1 - step

    @property
    def finish_row(self) -> int:
        return MIDDLE_ROW
