"""The descent set chosen again at the gate (``guidance.vd_set_at_gate``), flown."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from gnc.config import FailureConfig
from sim.config import load_scenario
from sim.run import Simulation
from sim.studies.compare import _method_overrides

SIX = Path(__file__).resolve().parents[2] / "configs" / "six_engines.toml"


def _six_pair(first: int, second: int, first_s: float, second_s: float, *extra):
    scn = load_scenario(SIX, [*_method_overrides(first, "loss", "ours"),
                              f"failure.time_s={first_s!r}", *extra])
    scn = replace(scn, failures=(FailureConfig(engine=second, mode="loss",
                                               time_s=second_s),))
    return Simulation(scn, history=False).run().summary


def test_six_engines_less_two_descend_on_the_three_that_reach_below_the_weight():
    """Engines 1 and 5 of six lost at 8 and 23 s: the braking takes 50 s and the vehicle
    meets the gate at some 38 t, lighter than the failure's guess. The four left balance
    no less than 130 kN: on them it climbed from 23 m to 58 m and ran out of propellant
    (session 27's table: 19.9 m/s at the ground). Chosen again at the gate, the triangle
    2, 4, 6 lands it."""
    on = _six_pair(1, 5, 8.0, 23.0)
    assert on["landed"] and on["gate_set_changes"] == 1
    assert not on["propellant_exhausted"]
    off = _six_pair(1, 5, 8.0, 23.0, "guidance.vd_set_at_gate=false")
    assert not off["landed"] and off["propellant_exhausted"]
    assert off["gate_set_changes"] == 0


def test_a_planned_braking_judges_its_stall_on_the_set_the_gate_would_fly():
    """Engines 1 and 3 of six lost at 8 and 25 s: hovering 25 m up to brake across, the
    stall rule (the descent's engines cannot sink from a hover: their least balanced
    thrust above 0.9 of the weight) read the four of the failure's set, 130 kN against
    141, and began the descent with 45 m/s across (37.7 m/s at the ground). Read on the
    three the gate flies, the braking takes the speed across out first."""
    s = _six_pair(1, 3, 8.0, 25.0)
    assert s["landed"] and s["touchdown_horizontal_speed_mps"] < 0.5
    assert s["gate_set_changes"] == 1
