"""The lit set's moment across the thrust (``gnc.feasibility.least_turn_moment``), against
a linear program over the throttle box per axis (scipy's HiGHS, independent of the closed
form), and what it is for the sets the planned braking flies."""

import itertools

import numpy as np
import pytest
from scipy.optimize import linprog

from gnc.config import VehicleConfig
from gnc.feasibility import AXES_ACROSS, least_turn_moment
from gnc.vehicle import PlantModel, engine_geometry

GEOM = engine_geometry(VehicleConfig())


def _q():
    return PlantModel.nominal(GEOM.n).effectiveness(GEOM)


def _lp_most(q, lit, lower, upper, axis):
    """The largest moment about ``axis`` (y, z) over the lit engines' throttle box."""
    idx = np.flatnonzero(lit)
    c = -(axis @ q[1:3, idx])
    res = linprog(c, bounds=list(zip(lower[idx], upper[idx], strict=True)), method="highs")
    assert res.status == 0
    return -res.fun


@pytest.mark.parametrize("size", [3, 4, 6, 8])
def test_the_weakest_axis_moment_is_the_least_of_the_linear_programs(size):
    q = _q()
    rng = np.random.default_rng(size)
    lower, upper = np.full(8, 0.2), np.ones(8)
    for combo in itertools.islice(itertools.combinations(range(8), size), 12):
        lit = np.zeros(8, bool)
        lit[list(combo)] = True
        eff = rng.uniform(0.4, 1.0, 8)  # estimated efficiencies scale the columns
        qe = q * eff
        stuck_lower = lower.copy()
        if size >= 4:  # one engine stuck at full among them
            stuck_lower[combo[0]] = upper[combo[0]]
        want = min(_lp_most(qe, lit, stuck_lower, upper, a) for a in AXES_ACROSS)
        got = least_turn_moment(qe, lit, stuck_lower, upper)
        assert got == pytest.approx(max(want, 0.0), rel=1e-9, abs=1e-6)


def test_the_four_a_hover_is_balanced_on_after_two_neighbours_turn_slowly():
    """Engines 1, 4, 5, 8 (the paper's descent set, and what 2 and 3 lost leave to hover
    on) make some 150 kN m across at their weakest, 0.5 rad/s^2 on a 38 t vehicle: the
    braking's turn upright slows for it (gnc.guidance._slewed); all eight make far more."""
    q = _q()
    lower, upper = np.full(8, 0.2), np.ones(8)
    four = np.zeros(8, bool)
    four[[0, 3, 4, 7]] = True
    m4 = least_turn_moment(q, four, lower, upper)
    m8 = least_turn_moment(q, np.ones(8, bool), lower, upper)
    inertia = VehicleConfig().inertia_full_kgm2[1] / VehicleConfig().mass_kg * 3.8e4
    assert 1.2e5 < m4 < 2.0e5
    assert 0.4 < m4 / inertia < 0.6
    assert m8 > 2.0 * m4
    assert least_turn_moment(q, np.zeros(8, bool), lower, upper) == 0.0
