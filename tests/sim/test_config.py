import pytest

from gnc.config import ConfigError
from sim.__main__ import main
from sim.config import load_scenario, scenario_from_dict, scenario_to_dict


def test_shipped_nominal_file_equals_builtin_defaults():
    assert load_scenario("configs/nominal.toml") == load_scenario()


def test_round_trip_through_plain_data():
    scn = load_scenario("configs/six_engines.toml")
    assert scenario_from_dict(scenario_to_dict(scn)) == scn


def test_overrides_reach_sections_and_engines():
    scn = load_scenario(None, ["allocation.backend=osqp", "vehicle.engines.3.max_thrust_n=9e4",
                               "failure.engine=3", "failure.mode=stuck"])
    assert scn.allocation.backend == "osqp"
    assert scn.vehicle.engine_value(2, "max_thrust_n") == 9e4
    assert scn.vehicle.engine_value(1, "max_thrust_n") == 1e5
    assert (scn.failure.engine, scn.failure.mode) == (3, "stuck")


@pytest.mark.parametrize("override, field", [
    ("vehicle.bogus=1", "vehicle.bogus"),
    ("vehicle.mass_kg=-5", "vehicle.mass_kg"),
    ("vehicle.throttle_min=0.9", "vehicle.throttle_min"),
    ("failure.engine=9", "failure.engine"),
    ("vehicle.engines_off_in_vertical=[2,9]", "vehicle.engines_off_in_vertical"),
    ("failure.mode=melted", "failure.mode"),
    ("allocation.backend=magic", "allocation.backend"),
    ("nosuch.key=1", "nosuch"),
])
def test_invalid_config_is_one_line_error_naming_the_field(override, field, capsys, tmp_path):
    sets = [override] + (["vehicle.throttle_max=0.5"] if "throttle_min" in override else [])
    argv = ["run", "--out", str(tmp_path)]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err
    assert field in err


def test_bad_toml_file_is_reported(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[vehicle\nmass_kg = 1")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_scenario(p)
    with pytest.raises(ConfigError, match="does not exist"):
        load_scenario(tmp_path / "missing.toml")
