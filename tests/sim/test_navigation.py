"""The radar truth sensors and the aided navigator in closed loop."""

import math

import numpy as np
import pytest

from gnc.config import ConfigError
from sim.config import load_scenario
from sim.radar import Radar
from sim.run import Simulation

QUIET = ["radar.altimeter_noise_fraction=0", "radar.altimeter_noise_floor_m=0",
         "radar.velocimeter_noise_fraction=0", "radar.velocimeter_noise_floor_mps=0",
         "radar.altimeter_bias_m=0"]


def _state(alt_m, tilt_rad=0.0, v_rel=(0.0, 0.0, 0.0), scn=None):
    """A truth state above the site at (lat, lon) = (0, 0): up = +x inertial, body +x
    tilted from up by ``tilt_rad`` about inertial +z."""
    scn = scn or load_scenario()
    site = scn.planet.radius_m + scn.site.elevation_m
    s = np.zeros(20)
    s[0] = site + alt_m
    omega = np.array([0.0, 0.0, scn.planet.rotation_radps])
    s[3:6] = np.asarray(v_rel) + np.cross(omega, s[0:3])
    # Rotation about +z by tilt: body +x = (cos, sin, 0).
    s[6:10] = (0.0, 0.0, math.sin(tilt_rad / 2), math.cos(tilt_rad / 2))
    s[13] = 40000.0
    return s, site, omega


def _radar(extra=()):
    scn = load_scenario(None, QUIET + list(extra))
    s, site, omega = _state(100.0, scn=scn)
    return Radar(scn.radar, site, omega, 100.0), scn


def test_altimeter_reads_the_slant_ranges_of_its_beams():
    radar, scn = _radar()
    s, _, _ = _state(100.0, scn=scn)
    m = radar.altimeter(0.0, s)
    # The antenna is 3 m below the CoM along body -x (vertical attitude): the nadir beam
    # reads 97 m, the canted ones 97 m / cos(off-nadir) over flat ground (the sphere's
    # curvature, 56^2 / 2R ~ 5e-4 m over their 56 m footprint offset, is inside rtol).
    assert m.beams == (0, 1, 2)
    cos_off = -radar.alt_beams[:, 0]
    np.testing.assert_allclose(m.values, 97.0 / cos_off, rtol=1e-5)
    assert abs(math.degrees(math.acos(cos_off[1])) - 30.0) < 0.01


def test_velocimeter_reads_the_line_of_sight_velocity():
    radar, scn = _radar()
    v = np.array([-20.0, 5.0, 0.0])  # descending at 20 m/s, drifting 5 m/s along +y
    s, _, omega = _state(500.0, v_rel=v, scn=scn)
    m = radar.velocimeter(0.0, s)
    beams = radar.vel_beams  # body = inertial at this attitude
    # The antenna, 3 m nearer the planet's centre than the CoM, moves slower with the
    # ground by omega x 3 m.
    v_ant = v + np.cross(omega, [3.0, 0.0, 0.0])
    np.testing.assert_allclose(m.values, beams[list(m.beams)] @ v_ant, atol=1e-9)
    assert m.beams == (0, 1, 2, 3)


def test_beams_drop_out_beyond_range_tilt_and_close_to_the_ground():
    radar, scn = _radar()
    far, _, _ = _state(5000.0, scn=scn)
    assert radar.altimeter(0.0, far).beams == ()  # beyond 4 km
    assert radar.velocimeter(0.0, far).beams == ()
    tilted, _, _ = _state(500.0, tilt_rad=math.radians(45.0), scn=scn)
    # Tilted 45 deg about +z: beams 1 and 2 (canted about body y) stay at 52 deg off nadir,
    # past the altimeter's 50; the nadir beam is at 45.
    assert radar.altimeter(0.0, tilted).beams == (0,)
    low, _, _ = _state(4.0, scn=scn)  # antenna 1 m above the ground
    assert radar.velocimeter(0.0, low).beams == ()
    assert radar.altimeter(0.0, low).beams == (0, 1, 2)


def test_radar_noise_and_bias_are_seeded():
    scn = load_scenario(None, ["radar.seed=3"])
    s, site, omega = _state(300.0, scn=scn)
    a = Radar(scn.radar, site, omega, 100.0).altimeter(0.0, s).values
    b = Radar(scn.radar, site, omega, 100.0).altimeter(0.0, s).values
    c = Radar(load_scenario(None, ["radar.seed=4"]).radar, site, omega, 100.0).altimeter(
        0.0, s).values
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


@pytest.mark.parametrize("setting, words", [
    ("navigation.filter=kalman", "navigation.filter"),
    ("radar.velocimeter_beams=[[0,0,0]]", "radar.velocimeter_beams[0]"),
    ("radar.altimeter_max_off_nadir_deg=95", "radar.altimeter_max_off_nadir_deg"),
    ("radar.preset=tds", "radar.preset"),
])
def test_bad_navigation_config_names_the_field(setting, words):
    with pytest.raises(ConfigError, match=words.replace("[", r"\[").replace("]", r"\]")):
        load_scenario(None, [setting])


@pytest.fixture(scope="module")
def ln200_runs():
    base = ["imu.preset=ln200", "imu.seed=5"]
    return {nav: Simulation(load_scenario(None, base + [f"navigation.filter={nav}"]),
                            history=False).run().summary for nav in ("strapdown", "eskf")}


def test_aided_navigation_at_touchdown_with_an_ln200(ln200_runs):
    sd, ek = ln200_runs["strapdown"], ln200_runs["eskf"]
    assert sd["landed"] and ek["landed"]
    assert ek["nav_velocity_error_mps"] < 0.05
    assert abs(ek["nav_altitude_error_m"]) < 0.5
    # What the radar sees (altitude, velocity) the filter knows far better than the
    # unaided navigator; horizontal position it cannot see (the drift before the radar
    # acquires the ground stays), so that is not compared here.
    assert sd["nav_velocity_error_mps"] > 3.0 * ek["nav_velocity_error_mps"]
    assert abs(sd["nav_altitude_error_m"]) > 10.0 * abs(ek["nav_altitude_error_m"])
    assert ek["radar_altimeter_updates"] > 500 and ek["radar_velocimeter_updates"] > 500
    assert ek["radar_refused_beams"] == 0
    assert abs(ek["touchdown_fpa_deg"] + 90.0) < 2.0
    assert "radar_altimeter_updates" not in sd


def test_initial_error_is_drawn_when_asked():
    base = ["navigation.filter=eskf", "sim.max_time_s=0.05", "adaptation.enabled=false"]
    known = Simulation(load_scenario(None, base), history=True).run().history
    drawn = Simulation(load_scenario(None, base + ["navigation.draw_initial_error=true"]),
                       history=True).run().history
    assert known["nav_position_error_m"][0] < 1e-6
    # 1 m per axis: a 3-D error of a few metres at most, never zero.
    assert 0.05 < drawn["nav_position_error_m"][0] < 5.0


def test_imu_study_flies_aided_beside_unaided_on_the_same_cases(tmp_path):
    from sim.studies.imu import run_imu_study

    df, paths = run_imu_study(1, out_dir=tmp_path, workers=1, plots=False, progress=False,
                              method="simplex", backend="pinv", navigation="eskf")
    assert sorted(df.navigation) == ["eskf", "strapdown"]
    assert df.imu_seed.nunique() == 1 and (df.error == "").all()
    ek = df[df.navigation == "eskf"].iloc[0]
    sd = df[df.navigation == "strapdown"].iloc[0]
    assert ek.nav_velocity_error_mps < sd.nav_velocity_error_mps
    ranges = paths["ranges"].read_text()
    assert "eskf max" in ranges and "strapdown max" in ranges
    assert "TD navigation velocity error" in ranges
