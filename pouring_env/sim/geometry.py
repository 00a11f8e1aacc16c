"""Cup and marble geometry: pure functions of the trial parameters, in SI units.

Cups are hollow prisms built from ``WALL_SEGMENTS`` box walls (MuJoCo collides a mesh as its
convex hull, so a hollow cup must be a union of convex geoms; sphere-box contacts are analytic
and fast). The inner cross-section is a regular polygon whose *area* equals that of the nominal
circle, so capacities are exact; the face-to-face width differs from the nominal diameter by
``1 - sqrt(pi / (N tan(pi/N)))`` (0.29% for N = 24).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from pouring_env.params import PourParams

MARBLE_RADIUS_M: Final = 0.0075  # 1.5 cm diameter (paper, section 4.1)
MARBLE_DENSITY_KG_M3: Final = 2829.42  # paper, section 4.1
MARBLE_VOLUME_M3: Final = 4.0 / 3.0 * math.pi * MARBLE_RADIUS_M**3
MARBLE_MASS_KG: Final = MARBLE_DENSITY_KG_M3 * MARBLE_VOLUME_M3

SOURCE_CAPACITY_M3: Final = 514.72e-6  # paper, section 4.1
# Chosen: an 8.5 cm inner diameter gives a 9.07 cm tall cup, a drinking-glass shape close to the
# paper's figure; 5.7 marble diameters across, so the pour stream is several marbles wide.
SOURCE_INNER_DIAMETER_M: Final = 0.085

WALL_SEGMENTS: Final = 24
# Walls are thicker than a marble radius so that no marble tunnels through in one step
# (2 mm walls lost marbles in the measured-facts probe).
WALL_THICKNESS_M: Final = 0.008
BOTTOM_THICKNESS_M: Final = 0.01

# Number of marbles that fill the source cup to its rim, measured with `pouring-spill measure-nfull`:
# 6 random over-full loads settled to 153, 152, 154, 158, 156, 154 below the rim (mean 154.5).
N_FULL: Final = 155


def cup_height_m(capacity_m3: float, inner_diameter_m: float) -> float:
    """Inner height of a cup with the given capacity and (equal-area) inner diameter."""
    return capacity_m3 / (math.pi * (inner_diameter_m / 2.0) ** 2)


def polygon_apothem_m(inner_diameter_m: float, segments: int = WALL_SEGMENTS) -> float:
    """Distance from the axis to each inner wall face so the polygon's area equals the circle's."""
    radius = inner_diameter_m / 2.0
    return radius * math.sqrt(math.pi / (segments * math.tan(math.pi / segments)))


def polygon_area_m2(apothem_m: float, segments: int = WALL_SEGMENTS) -> float:
    """Area of the regular polygon with the given apothem."""
    return segments * apothem_m**2 * math.tan(math.pi / segments)


@dataclass(frozen=True, slots=True)
class CupGeometry:
    """Inner dimensions of one cup (metres, cubic metres)."""

    capacity_m3: float
    inner_diameter_m: float

    @property
    def height_m(self) -> float:
        return cup_height_m(self.capacity_m3, self.inner_diameter_m)

    @property
    def apothem_m(self) -> float:
        return polygon_apothem_m(self.inner_diameter_m)

    @property
    def outer_radius_m(self) -> float:
        """Radius of the circle through the outer wall corners (the cup's footprint)."""
        return (self.apothem_m + WALL_THICKNESS_M) / math.cos(math.pi / WALL_SEGMENTS)


SOURCE_CUP: Final = CupGeometry(SOURCE_CAPACITY_M3, SOURCE_INNER_DIAMETER_M)


def target_cup(params: PourParams) -> CupGeometry:
    """The target cup for a trial: capacity RC * source capacity, rim diameter RD * source's."""
    return CupGeometry(params.rc * SOURCE_CAPACITY_M3, params.rd * SOURCE_INNER_DIAMETER_M)


def marble_count(fu: float, n_full: int = N_FULL) -> int:
    """Marbles loaded for fullness ``fu``: round(FU * N_full), at least one."""
    return max(1, round(fu * n_full))


def poured_volume_m3(poured_count: int, n_full: int = N_FULL) -> float:
    """Bulk volume of poured marbles: each marble stands for source capacity / N_full."""
    return poured_count * SOURCE_CAPACITY_M3 / n_full
