"""A maneuver flown again on an estimate just adopted (eight engines lagging 0.13 s +- 25 %
behind 0.03 s, engine 8 stuck and shut): its fit's engine model starts from the throttles
flown last, the window before it (``gnc.adaptation.Adaptation._complete``), not from those
flown before the first window."""

import pytest

from sim.config import load_scenario
from sim.run import Simulation
from sim.studies.compare import _method_overrides

SLOWEST = ("engine_dynamics.lag_s=0.13", "engine_dynamics.lag_spread=0.25",
           "engine_dynamics.delay_s=0.03", "engine_dynamics.seed=11")


def _stuck_8(time_s: float) -> dict:
    scn = load_scenario(None, [*_method_overrides(8, "stuck", "ours"),
                               f"failure.time_s={time_s}", *SLOWEST])
    return Simulation(scn, history=False).run().summary


def test_a_repeat_reads_the_plant():
    s = _stuck_8(9.6)
    assert s["repeated_maneuvers"] == 1 and s["locked_out_engines"] == [8]
    assert s["fit_error"] < 0.01 and s["landed"]


@pytest.mark.parametrize("time_s", [9.6, 27.9])
def test_without_the_last_window_in_its_history_the_repeats_tumble_the_vehicle(
        monkeypatch, time_s):
    """The history left as it was before the first window (at 15.8 s, six seconds stale):
    two repeats read the lag at 0.107 s and the engines at 0.67-0.98 (fit 0.36), and the
    vehicle tumbles in the vertical descent; with it, it lands. Flown with the repeat at
    once after the estimate that shut the engine, as when this was found: since session 20
    the repeat waits for the detector (``CONFIRM_SHUT_S``), and its window, 0.85 s later,
    no longer follows the one before it (the stale history then costs nothing here)."""
    import gnc.flight_software as fsw_module

    monkeypatch.setattr(fsw_module, "CONFIRM_SHUT_S", -float("inf"))
    assert _stuck_8(time_s)["landed"]
    from gnc.adaptation import Adaptation

    monkeypatch.setattr(Adaptation, "_complete", lambda self, finish: finish())
    s = _stuck_8(time_s)
    assert s["fit_error"] > 0.3 and not s["landed"]
