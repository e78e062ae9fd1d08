"""The compiled twins (sim.compiled) against the plain reference code."""

import numpy as np
import pytest

from sim.compiled import pack_params, rk4_step
from sim.config import load_scenario
from sim.dynamics import BodyParams
from sim.dynamics import rk4_step as rk4_reference
from sim.run import Simulation

PARAMS = BodyParams(4.2828e13, 3.3962e6, 1.96045e-3, (1.2e-2, 3.1, 3.1), (0.4, 0.1, -0.2),
                    1.0)


def test_one_step_equals_the_reference_on_random_states():
    rng = np.random.default_rng(7)
    packed = pack_params(PARAMS)
    for _ in range(200):
        s = np.zeros(20)
        s[0:3] = rng.normal(0, 1, 3) * 3.4e6
        s[3:6] = rng.normal(0, 300, 3)
        q = rng.normal(0, 1, 4)
        s[6:10] = q / np.linalg.norm(q)
        s[10:13] = rng.normal(0, 0.3, 3)
        s[13] = rng.uniform(3e4, 5e4)
        s[14:] = rng.normal(0, 1, 6)  # the accumulators restart: must be ignored
        f, m = rng.normal(0, 1e5, 3), rng.normal(0, 1e5, 3)
        ref = rk4_reference(s, 0.01, f, m, 30.0, PARAMS)
        got = rk4_step(s, 0.01, f, m, 30.0, packed)
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("backend", ["pinv", "daqp"])
def test_a_whole_flight_equals_the_reference_to_1e9(backend):
    """Same trajectory to 1e-9 relative over a full closed-loop flight with a failure,
    engine lag and an IMU with errors (the loop feeds any difference back); with the
    paper's allocation and with a bounded QP, whose vertical descent flies new weights
    (a compiled front end that kept the old ones flew 0.02 off in throttle there)."""
    sets = ["failure.engine=3", "failure.mode=loss", "engine_dynamics.lag_s=0.05",
            "imu.preset=ln200", f"allocation.backend={backend}"]
    runs = [Simulation(load_scenario(None, sets + [f"sim.compiled={c}"]), history=True).run()
            for c in ("true", "false")]
    a, b = (r.history for r in runs)
    assert len(a["time_s"]) == len(b["time_s"])
    for key in ("altitude_m", "speed_mps", "tilt_deg", "mass_kg", "thrust_n"):
        x, y = np.asarray(a[key]), np.asarray(b[key])
        scale = np.abs(y).max()
        assert np.abs(x - y).max() <= 1e-9 * scale, key
    assert runs[0].summary["landed"] == runs[1].summary["landed"]


ENGINE_CASES = {
    "static": dict(lag_s=0.0),
    "lag": dict(lag_s=0.05),
    "lags apart, dead time, slew": dict(lag_s=np.linspace(0.0, 0.12, 8), delay_steps=3,
                                        rate_limit_per_s=2.0),
    "dead time only": dict(lag_s=0.0, delay_steps=1),
}


@pytest.mark.parametrize("case", list(ENGINE_CASES))
def test_the_compiled_engines_step_as_the_reference(case):
    """Random commands outside and inside the range, engines lit and unlit, and a
    failure of every mode (a stuck engine that cannot shut among them) starting mid-stream:
    each output of every step the same as the plain engine model's, to rounding."""
    from gnc.config import FailureConfig, VehicleConfig
    from gnc.vehicle import engine_geometry
    from sim.engines import Engines

    geom = engine_geometry(VehicleConfig())
    failures = [FailureConfig(engine=2, mode="loss", time_s=0.3),
                FailureConfig(engine=5, mode="stuck", time_s=0.5, can_shut_down=False),
                FailureConfig(engine=7, mode="partial", time_s=0.7, efficiency=0.4),
                FailureConfig(engine=4, mode="stuck", time_s=0.9)]
    ref, fast = (Engines(geom, failure=failures, compiled=c, **ENGINE_CASES[case])
                 for c in (False, True))
    rng = np.random.default_rng(3)
    dt = 0.01
    last = None
    for k in range(150):
        command = rng.uniform(-0.2, 1.3, 8)
        lit = rng.random(8) > 0.2
        if k % 7 and last is not None:  # held commands, as the flight software's rate gives them
            command, lit = last
        last = command, lit
        a, b = (e.step(command, lit, k * dt, dt, propellant_kg=1e9 if k < 140 else 5.0)
                for e in (ref, fast))
        for name in ("throttle", "thrust_n", "force_b", "moment_b", "clip_amount"):
            x, y = getattr(b, name), getattr(a, name)
            np.testing.assert_allclose(x, y, rtol=1e-13, atol=1e-9, err_msg=f"{name} @ {k}")
        assert b.mdot_kgps == pytest.approx(a.mdot_kgps, rel=1e-13)
        np.testing.assert_array_equal(b.clipped, a.clipped)
        np.testing.assert_allclose(fast.state, ref.state, rtol=1e-13, atol=1e-15)


def test_the_imu_study_prints_the_same_tables_on_either_path(tmp_path):
    """Issue 18's condition for the speed: the IMU Monte Carlo's tables (correlation,
    min / mean / max) the same text on the compiled path as on the plain reference code
    for the same seed (four cases with the default failure, maneuver and OSQP), and
    every outcome the same to 1e-9."""
    import pandas as pd

    from sim.studies.imu import run_imu_study

    paths = {}
    for compiled in ("true", "false"):
        _, paths[compiled] = run_imu_study(
            4, out_dir=tmp_path / compiled, workers=1, plots=False, progress=False,
            overrides=(f"sim.compiled={compiled}",))
    for table in ("correlation", "ranges"):
        assert paths["true"][table].read_text() == paths["false"][table].read_text(), table
    a, b = (pd.read_parquet(paths[c]["results"]) for c in ("true", "false"))
    assert (a.error == "").all() and a.landed.all()
    for col in ("touchdown_vertical_speed_mps", "touchdown_pitch_deg", "fit_error",
                "nav_position_error_m"):
        np.testing.assert_allclose(a[col], b[col], rtol=1e-9, atol=1e-12, err_msg=col)


@pytest.mark.parametrize("propellant_kg", [1e9, 0.05, 0.0])
def test_the_fused_physics_step_is_the_plain_parts_one_after_another(propellant_kg):
    """Engines (a failure, a lag), the rigid body and an IMU with errors in one compiled
    call against the plain engine model, RK4 and IMU: the engine output, the new state and
    the increments the same to rounding, with full tanks, the last drop (a fraction of the
    step's thrust) and empty tanks."""
    from gnc.config import FailureConfig, VehicleConfig
    from gnc.vehicle import engine_geometry
    from sim.compiled import FusedPhysics
    from sim.config import imu_errors
    from sim.engines import Engines
    from sim.imu import Imu

    geom = engine_geometry(VehicleConfig())
    fail = FailureConfig(engine=4, mode="stuck", time_s=0.02, can_shut_down=False)
    e_ref, e_fast = (Engines(geom, 0.05, failure=fail, compiled=c) for c in (False, True))
    errors = imu_errors(load_scenario(None, ["imu.preset=mimu"]).imu)
    i_ref, i_fast = Imu(errors, seed=4), Imu(errors, seed=4)
    fused = FusedPhysics(e_fast, i_fast, pack_params(PARAMS))
    rng = np.random.default_rng(9)
    s = np.zeros(20)
    s[0:3], s[3:6] = (3.3962e6 + 2000.0, 0.0, 0.0), (-80.0, 10.0, 5.0)
    s[6:10], s[13] = (0.0, 0.0, 0.0, 1.0), 4.0e4
    for k in range(6):
        command, lit = rng.uniform(0.3, 1.0, 8), rng.random(8) > 0.1
        eng = e_ref.step(command, lit, k * 0.01, 0.01, propellant_kg=propellant_kg)
        s_ref = rk4_reference(s, 0.01, eng.force_b, eng.moment_b, eng.mdot_kgps, PARAMS)
        dv, dth = i_ref.measure(s_ref[14:17], s_ref[17:20], 0.01)
        got, s_new, dv_f, dth_f, finite, r = fused.step(s, command, lit, k * 0.01, 0.01,
                                                         propellant_kg)
        for name in ("throttle", "thrust_n", "force_b", "moment_b"):
            np.testing.assert_allclose(getattr(got, name), getattr(eng, name), rtol=1e-12,
                                       atol=1e-9, err_msg=name)
        assert got.mdot_kgps == pytest.approx(eng.mdot_kgps, rel=1e-12, abs=1e-15)
        np.testing.assert_allclose(s_new, s_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.r_[dv_f, dth_f], np.r_[dv, dth], rtol=1e-12,
                                   atol=1e-15)
        assert finite and r == pytest.approx(np.linalg.norm(s_ref[0:3]), rel=1e-15)
        if propellant_kg == 0.0:
            assert not got.thrust_n.any()
        s = s_new


def test_the_fused_step_without_its_engine_output_steps_the_same():
    """The run loop skips the engine output on steps the flight software does not take
    (``output=False``): None in its place, and the states, increments and engine memory
    (lag, failure) the same to the bit as a twin that builds it every step."""
    from gnc.config import FailureConfig, VehicleConfig
    from gnc.vehicle import engine_geometry
    from sim.compiled import FusedPhysics
    from sim.config import imu_errors
    from sim.engines import Engines
    from sim.imu import Imu

    geom = engine_geometry(VehicleConfig())
    fail = FailureConfig(engine=2, mode="partial", efficiency=0.4, time_s=0.03)
    errors = imu_errors(load_scenario(None, ["imu.preset=ln200"]).imu)
    twins = [FusedPhysics(Engines(geom, 0.05, failure=fail, compiled=True),
                          Imu(errors, seed=6), pack_params(PARAMS)) for _ in range(2)]
    rng = np.random.default_rng(2)
    s = np.zeros(20)
    s[0:3], s[3:6], s[6:10], s[13] = (3.3962e6 + 900.0, 0.0, 0.0), (-40.0, 3.0, 1.0), \
        (0.0, 0.0, 0.0, 1.0), 4.0e4
    a = b = s
    for k in range(40):
        command, lit = rng.uniform(0.2, 1.0, 8), rng.random(8) > 0.1
        got_a = twins[0].step(a, command, lit, k * 0.01, 0.01, 1e9)
        got_b = twins[1].step(b, command, lit, k * 0.01, 0.01, 1e9, output=k % 2 == 0)
        assert (got_b[0] is None) == (k % 2 == 1)
        for x, y in zip(got_a[1:], got_b[1:], strict=True):
            assert np.asarray(x).tobytes() == np.asarray(y).tobytes(), k
        a, b = got_a[1], got_b[1]
