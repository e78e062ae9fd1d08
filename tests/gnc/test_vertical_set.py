"""The vertical-descent lit set: the policy of ``gnc.flight_software.vertical_engine_off``
at the weak-engine boundary (efficiencies 0.25-0.45 around the 0.3 lockout line), checked
against a brute-force evaluation of every set."""

import itertools

import numpy as np
import pytest
from scipy.optimize import linprog

from gnc.config import VehicleConfig
from gnc.flight_software import (
    AUTHORITY_KEEP,
    GATE_MASS_FRACTION,
    HOVER_MARGIN,
    gate_vertical_set,
    vertical_engine_off,
    vertical_set_score,
)
from gnc.planet import PlanetModel
from gnc.vehicle import PlantModel, engine_geometry, reference_scales

VEH = VehicleConfig()
GEOM = engine_geometry(VEH)
SCALES = reference_scales(VEH)
G = PlanetModel.mars().surface_gravity_mps2
MASS = 43000.0
PLANNED_OFF = np.ones(8, bool)
PLANNED_OFF[[0, 3, 4, 7]] = False  # the paper's set: engines 1, 4, 5, 8 lit


def _plant(engine, eff, lockout=0.3):
    e = np.ones(8)
    e[engine - 1] = eff
    locked = np.zeros(8, bool)
    if eff < lockout:
        locked[engine - 1] = True
        e[engine - 1] = 0.0
    return PlantModel(e, np.zeros(3)), locked


def _lit(off):
    return tuple(int(i) + 1 for i in np.nonzero(~off)[0])


def _hovers_lp(plant, combo):
    """Independent check of the hover: is there any throttle vector inside the margin box
    meeting the zero-moment hover (a feasibility LP, not the policy's own test)?"""
    return _hovers_at(GEOM, SCALES, plant, combo, MASS * GATE_MASS_FRACTION)


def test_the_paper_set_is_kept_while_every_engine_is_healthy():
    for engine in range(1, 9):
        plant, locked = _plant(engine, 1.0)
        off = vertical_engine_off(plant, GEOM, SCALES, MASS, locked, PLANNED_OFF, G)
        assert _lit(off) == (1, 4, 5, 8)
    # A failure outside the set leaves it alone.
    plant, locked = _plant(3, 0.0)
    off = vertical_engine_off(plant, GEOM, SCALES, MASS, locked, PLANNED_OFF, G)
    assert _lit(off) == (1, 4, 5, 8)


@pytest.mark.parametrize("engine", [1, 4, 5, 8])
@pytest.mark.parametrize("eff", [0.25, 0.28, 0.3, 0.32, 0.35, 0.4, 0.45])
def test_a_weak_engine_in_the_set_at_the_lockout_boundary(engine, eff):
    plant, locked = _plant(engine, eff)
    off = vertical_engine_off(plant, GEOM, SCALES, MASS, locked, PLANNED_OFF, G)
    lit = [i - 1 for i in _lit(off)]
    assert len(lit) == 4 and not locked[lit].any()
    # The chosen set hovers inside the range with margin (independent LP) ...
    assert _hovers_lp(plant, lit)
    q = plant.effectiveness(GEOM) / SCALES[:, None]
    target = np.array([MASS * GATE_MASS_FRACTION * G / SCALES[0], 0.0, 0.0])
    lo, hi = GEOM.throttle_min, GEOM.throttle_max
    chosen = vertical_set_score(q, lit, target, lo, hi)
    healthy = [i for i in range(8) if not locked[i]]
    scores = {c: vertical_set_score(q, c, target, lo, hi)
              for c in itertools.combinations(healthy, 4)}
    planned = (0, 3, 4, 7)
    full = vertical_set_score(PlantModel.nominal(8).effectiveness(GEOM) / SCALES[:, None],
                              planned, target, lo, hi)
    if tuple(lit) == planned:
        # ... kept only if it keeps enough of its healthy authority ...
        assert chosen.hovers and chosen.authority >= AUTHORITY_KEEP * full.authority
    else:
        # ... else the best of all healthy sets (brute force over the 70 or 35 sets).
        best = max(s.authority for s in scores.values() if s.hovers)
        assert chosen.authority == pytest.approx(best)
        assert planned not in scores or not scores[planned].hovers or \
            scores[planned].authority < AUTHORITY_KEEP * full.authority
    # Every set chosen here keeps at least a fifth of the healthy set's authority.
    assert chosen.authority > 0.2 * full.authority


def test_the_weak_engine_leaves_the_set_monotonically():
    """If an engine at efficiency e is taken out of the set, so it is at any lower e."""
    for engine in (1, 5):
        dropped = []
        for eff in np.linspace(0.31, 1.0, 24):
            plant, locked = _plant(engine, eff)
            off = vertical_engine_off(plant, GEOM, SCALES, MASS, locked, PLANNED_OFF, G)
            dropped.append(bool(off[engine - 1]))
        first_kept = dropped.index(False)
        assert not any(dropped[first_kept:]), dropped
        assert dropped[0], "a 0.31 engine must not fly the vertical descent"


def _six():
    from pathlib import Path

    from gnc.config import build, read_toml

    root = Path(__file__).resolve().parents[2]
    veh = build(VehicleConfig, read_toml(root / "configs" / "six_engines.toml")["vehicle"],
                "vehicle")
    return veh, engine_geometry(veh), reference_scales(veh)


def _hovers_at(geom, scales, plant, combo, mass_kg):
    """The feasibility LP of :func:`_hovers_lp` for any vehicle and mass [kg]."""
    q = plant.effectiveness(geom)[:, combo] / scales[:, None]
    target = np.array([mass_kg * G / scales[0], 0.0, 0.0])
    res = linprog(np.zeros(len(combo)), A_eq=q, b_eq=target,
                  bounds=[(geom.throttle_min[i] + HOVER_MARGIN,
                           geom.throttle_max[i] - HOVER_MARGIN) for i in combo],
                  method="highs")
    return res.status == 0


def test_at_the_gate_a_smaller_set_reaches_below_a_weight_the_planned_size_cannot():
    """Six engines, 1 and 5 lost: the one set of four left (2, 3, 4, 6) balances no less
    than 130 kN, above a 38 t vehicle's weight with the hover margin (an independent LP:
    no throttles inside the margin box hover it); the gate's choice is the triangle 2, 4,
    6, the only set of three that hovers (by the LP over every one). Heavier (46 t), the
    four hover and stay (None: a smaller set only when the set cannot hover)."""
    _, geom, scales = _six()
    eff = np.ones(6)
    eff[[0, 4]] = 0.0
    plant = PlantModel(eff, np.zeros(3))
    locked = eff == 0.0
    four = (1, 2, 3, 5)
    light, heavy = 38000.0, 46000.0
    assert not _hovers_at(geom, scales, plant, list(four), light)
    off = gate_vertical_set(plant, geom, scales, light, locked, four, G)
    assert _lit(off) == (2, 4, 6)
    hover3 = [c for c in itertools.combinations(four, 3)
              if _hovers_at(geom, scales, plant, list(c), light)]
    assert hover3 == [(1, 3, 5)]
    assert _hovers_at(geom, scales, plant, list(four), heavy)
    assert gate_vertical_set(plant, geom, scales, heavy, locked, four, G) is None


def test_at_the_gate_a_moment_estimate_alone_changes_no_set():
    """A poor estimate's moment bias (six engines lagging 0.13 s, engine 2 at 0.3: the fit
    read a yaw bias of 0.44 and engine 4 at 0.79) leaves the set the failure chose, which
    hovers the weight at zero moment, as it is; and no set that hovers only without the
    bias is chosen (a set of three has nothing to spare for a wrong moment: 2, 3, 6 on
    that estimate turned the vehicle over)."""
    _, geom, scales = _six()
    eff = np.array([1.009, 0.405, 0.938, 0.787, 0.956, 0.977])
    bias = np.array([0.1417, -0.0897, 0.4404])
    plant = PlantModel(eff, bias)
    locked = np.zeros(6, bool)
    lit = (0, 1, 2, 4)
    mass = 39505.6
    assert gate_vertical_set(plant, geom, scales, mass, locked, lit, G) is None
    target = np.array([mass * G / scales[0], 0.0, 0.0]) - bias
    q = plant.effectiveness(geom) / scales[:, None]
    assert not vertical_set_score(q, lit, target, geom.throttle_min, geom.throttle_max).hovers
    # Engines 1 and 5 lost at 38 t (the triangle 2, 4, 6 reaches the weight, the four do
    # not): with a yaw bias of 0.44 the triangle no longer hovers on the estimate, and
    # nothing is chosen; with 0.2 it still does, and is.
    eff = np.array([0.0, 1.0, 1.0, 1.0, 0.0, 1.0])
    for yaw, want in ((0.44, None), (0.2, (2, 4, 6))):
        plant = PlantModel(eff, np.array([0.0, 0.0, yaw]))
        off = gate_vertical_set(plant, geom, scales, 38000.0, eff == 0.0, (1, 2, 3, 5), G)
        assert (None if off is None else _lit(off)) == want
