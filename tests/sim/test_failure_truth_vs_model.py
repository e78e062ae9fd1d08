"""One failure description, two uses held together: the simulated steady-state wrench of
every failure equals what the flight software's plant model predicts for its mode."""

import numpy as np
import pytest

from gnc.config import FAILURE_MODES, FailureConfig, VehicleConfig, build, read_toml
from gnc.vehicle import PlantModel, engine_geometry, reference_scales
from sim.engines import Engines
from tests.gnc.test_allocation_reference import ROOT


def _vehicles():
    six = build(VehicleConfig, read_toml(ROOT / "configs" / "six_engines.toml")["vehicle"],
                "vehicle")
    return {"eight": VehicleConfig(), "six": six}


@pytest.mark.parametrize("layout", ["eight", "six"])
@pytest.mark.parametrize("mode", FAILURE_MODES)
@pytest.mark.parametrize("can_shut_down", [True, False])
def test_simulated_wrench_equals_the_plant_model(layout, mode, can_shut_down):
    veh = _vehicles()[layout]
    geom = engine_geometry(veh)
    scales = reference_scales(veh)
    rng = np.random.default_rng(0)
    for engine in range(1, geom.n + 1):
        f = FailureConfig(engine=engine, mode=mode, efficiency=0.37, time_s=0.5,
                          can_shut_down=can_shut_down)
        for shut in (False, True):
            lit = np.ones(geom.n, bool)
            lit[engine - 1] = not shut
            t = rng.uniform(0.25, 0.95, geom.n)
            eng = Engines(geom, 0.0, failure=f)
            out = eng.step(t, lit, 1.0, 0.01)  # after the onset, settled (no dynamics)
            sim_wrench = np.array([out.force_b[0], out.moment_b[1], out.moment_b[2]])
            model = PlantModel.after_failure(f, geom, scales, locked_out=~lit)
            flown = np.where(lit, t, 0.0)
            predicted = model.effectiveness(geom) @ flown + model.bias_vector(scales)
            np.testing.assert_allclose(sim_wrench, predicted, rtol=1e-12, atol=1e-6)


def test_no_failure_is_the_nominal_plant():
    geom = engine_geometry(VehicleConfig())
    m = PlantModel.after_failure(FailureConfig(), geom, reference_scales(VehicleConfig()))
    assert np.all(m.efficiency == 1.0) and np.all(m.bias == 0.0)
