"""A maneuver flown again on an estimate just adopted (eight engines lagging 0.13 s +- 25 %
behind 0.03 s, engine 8 stuck and shut): its fit's engine model starts from the throttles
flown last (``gnc.adaptation.Adaptation._complete``), and its window opens once the
engines have settled on the new model (``gnc.flight_software.REPEAT_SETTLE_S``)."""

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


@pytest.mark.parametrize("time_s", [9.6, 27.9])
def test_a_repeat_reads_the_plant(time_s):
    s = _stuck_8(time_s)
    assert s["repeated_maneuvers"] == 1 and s["locked_out_engines"] == [8]
    assert s["fit_error"] < 0.01 and s["landed"]


def test_without_the_last_window_in_its_history_a_repeat_reads_it_poorly(monkeypatch):
    """The history left as it was before the first window (6 s stale at 15.8 s): the
    repeat at 9.6 s reads the plant at 0.077 instead of 0.001."""
    from gnc.adaptation import Adaptation

    monkeypatch.setattr(Adaptation, "_complete", lambda self, finish: finish())
    assert _stuck_8(9.6)["fit_error"] > 0.05


def test_without_the_settle_a_repeat_reads_the_jump_into_the_plant(monkeypatch):
    """Opened at once, the repeat at 27.9 s starts on each engine's jump to the new model
    and reads engine 2 at 1.56 +- 0.20 (fit 0.31)."""
    import gnc.flight_software as fsw_module

    monkeypatch.setattr(fsw_module, "REPEAT_SETTLE_S", 0.0)
    assert _stuck_8(27.9)["fit_error"] > 0.1


def test_without_both_the_repeats_tumble_the_vehicle(monkeypatch):
    import gnc.flight_software as fsw_module
    from gnc.adaptation import Adaptation

    monkeypatch.setattr(Adaptation, "_complete", lambda self, finish: finish())
    monkeypatch.setattr(fsw_module, "REPEAT_SETTLE_S", 0.0)
    s = _stuck_8(9.6)
    assert s["fit_error"] > 0.3 and not s["landed"]
