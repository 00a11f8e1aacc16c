import math

import mujoco
import numpy as np
import pytest

from pouring_env.params import PourParams
from pouring_env.sim import geometry as geo
from pouring_env.sim.pour import SimConfig
from pouring_env.sim.scene import build_spec


def _inner_apothem(model: mujoco.MjModel, prefix: str, center_xy: np.ndarray) -> np.ndarray:
    """Distance from the cup axis to the inner face of each wall, read off the compiled model."""
    out = []
    for k in range(geo.WALL_SEGMENTS):
        g = model.geom(f"{prefix}_wall{k}")
        center = model.geom_pos[g.id][:2] - center_xy
        out.append(np.linalg.norm(center) - model.geom_size[g.id][0])
    return np.array(out)


@pytest.mark.parametrize(("rc", "rd"), [(0.5, 0.5), (1.0, 1.0), (2.0, 1.5), (0.7, 1.3)])
def test_target_capacity_and_diameter_within_one_percent(rc: float, rd: float) -> None:
    params = PourParams(rc=rc, fu=0.5, rd=rd)
    model = build_spec(params, SimConfig(), n_marbles=1).compile()
    apothem = _inner_apothem(model, "target", np.zeros(2))
    np.testing.assert_allclose(apothem, apothem[0], rtol=1e-9)
    wall = model.geom("target_wall0")
    height = 2 * model.geom_size[wall.id][2]
    capacity = geo.polygon_area_m2(apothem[0]) * height
    assert capacity == pytest.approx(rc * geo.SOURCE_CAPACITY_M3, rel=0.01)
    # face-to-face width against the nominal diameter
    assert 2 * apothem[0] == pytest.approx(rd * geo.SOURCE_INNER_DIAMETER_M, rel=0.01)


def test_source_capacity_matches_paper() -> None:
    cup = geo.SOURCE_CUP
    area = geo.polygon_area_m2(cup.apothem_m)
    assert area * cup.height_m == pytest.approx(514.72e-6, rel=1e-6)
    assert cup.height_m == pytest.approx(514.72e-6 / (math.pi * 0.0425**2))


def test_marble_mass_from_paper_density() -> None:
    assert geo.MARBLE_MASS_KG == pytest.approx(2829.42 * 4 / 3 * math.pi * 0.0075**3)
    model = build_spec(PourParams(1.0, 0.5, 1.0), SimConfig(), n_marbles=2).compile()
    assert model.body("marble0").mass[0] == pytest.approx(geo.MARBLE_MASS_KG, rel=1e-6)


def test_marble_count_and_poured_volume() -> None:
    assert geo.marble_count(1.0) == geo.N_FULL
    assert geo.marble_count(0.5) == round(0.5 * geo.N_FULL)
    assert geo.poured_volume_m3(geo.N_FULL) == pytest.approx(geo.SOURCE_CAPACITY_M3)
