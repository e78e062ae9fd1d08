import json

import numpy as np
import pytest

from design.multisine import DesignError, design, from_json, main, rpf


@pytest.fixture(scope="module")
def designs():
    return {(T, m): design(T, 0.05, method=m) for T in (1.5, 4.0)
            for m in ("casadi", "simplex", "schroeder")}


def test_inputs_are_orthogonal_zero_mean_and_scaled(designs):
    for d in designs.values():
        s = d.signals
        gram = s @ s.T
        norms = np.sqrt(np.diag(gram))
        off = gram - np.diag(np.diag(gram))
        assert np.abs(off).max() < 1e-9 * norms.max() ** 2
        assert np.abs(s.mean(axis=1)).max() < 1e-12
        np.testing.assert_allclose(np.abs(s).max(axis=1), 0.05)
        freqs = np.concatenate([i.freqs_hz for i in d.inputs])
        assert len(set(np.round(freqs, 9))) == len(freqs)  # no shared frequency


@pytest.mark.parametrize("T", [1.5, 4.0])
def test_casadi_beats_simplex_and_schroeder(designs, T):
    worst = {m: max(i.rpf for i in designs[(T, m)].inputs)
             for m in ("casadi", "simplex", "schroeder")}
    assert worst["casadi"] <= worst["simplex"] + 1e-9
    assert worst["casadi"] < worst["schroeder"]
    for d in (designs[(T, "casadi")],):  # reported RPF is the RPF of the sampled signal
        for i, inp in enumerate(d.inputs):
            assert inp.rpf == pytest.approx(rpf(d.signals[i]))


def test_free_amplitudes_lower_the_two_tone_peak_factor():
    flat = design(1.5, 0.05, starts=4)
    free = design(1.5, 0.05, starts=4, free_amplitudes=True)
    assert max(i.rpf for i in free.inputs) < max(i.rpf for i in flat.inputs)
    for inp in free.inputs:  # every tone keeps >= 50 % of the flat power
        g = len(inp.amplitudes)
        assert np.all(inp.amplitudes ** 2 >= 0.5 * 2.0 / g - 1e-6)


def test_too_short_a_maneuver_is_refused_with_the_smallest_T():
    with pytest.raises(DesignError, match=r"T >= 0\.75"):
        design(0.5, 0.05)


def test_cli_json_contract_and_determinism(tmp_path, capsys):
    outs = []
    for k in range(2):
        f = tmp_path / f"d{k}.json"
        assert main(["--T", "1.5", "--amp", "0.05", "--starts", "3", "--seed", "7",
                     "--out", str(f), "--plot", str(tmp_path / "d.png")]) == 0
        outs.append(f.read_text())
    assert outs[0] == outs[1]
    data = json.loads(outs[0])
    assert set(data) == {"T_s", "fs_hz", "amp", "method", "objective", "seed", "time_s",
                         "inputs", "signals"}
    assert set(data["inputs"][0]) == {"freqs_hz", "amplitudes", "phases_rad", "rpf"}
    assert len(data["signals"]) == 8 and len(data["signals"][0]) == len(data["time_s"]) == 150
    np.testing.assert_allclose(from_json(data).signals, data["signals"])
    assert "RPF" in capsys.readouterr().out
    assert main(["--T", "0.3", "--amp", "0.05"]) == 2


def test_vehicle_objective_cuts_the_net_moment_peak_and_keeps_the_rpf_bound():
    from design.multisine import net_moment_peaks
    from gnc.config import VehicleConfig
    from gnc.vehicle import PlantModel, engine_geometry

    geom = engine_geometry(VehicleConfig())
    arms = PlantModel.nominal(geom.n).effectiveness(geom)[1:3]  # arrays, not gnc objects
    base = design(1.5, 0.05, starts=2)
    veh = design(1.5, 0.05, starts=2, objective="vehicle", moment_arms=arms, rpf_bound=1.45)
    assert veh.objective == "vehicle"
    assert net_moment_peaks(veh.signals, arms).max() < 0.8 * net_moment_peaks(
        base.signals, arms).max()
    assert max(i.rpf for i in veh.inputs) <= 1.45 + 1e-6
    gram = veh.signals @ veh.signals.T  # still orthogonal: same frequencies, new phases
    assert np.abs(gram - np.diag(np.diag(gram))).max() < 1e-9 * np.diag(gram).max()
    with pytest.raises(DesignError, match="needs method = 'casadi'"):
        design(1.5, 0.05, method="simplex", objective="vehicle")


def test_response_matrix_is_the_convolution():
    from design.multisine import response_matrix

    rng = np.random.default_rng(3)
    h, u = rng.normal(size=40), rng.normal(size=25)
    np.testing.assert_allclose(response_matrix(h, 25, 0.01) @ u,
                               np.convolve(h, u)[:40] * 0.01, rtol=1e-12, atol=1e-14)


def test_vehicle_objective_cuts_the_closed_loop_attitude_excursion():
    """With the flight software's closed-loop response the vehicle objective minimises the
    attitude excursion the maneuver drives (linear prediction here; the full simulation's
    is ``python -m sim.excursion``), keeping each input's RPF under the bound."""
    from design.multisine import attitude_peaks, response_matrix
    from gnc.config import ControlConfig, VehicleConfig
    from gnc.linear.loops import attitude_impulse_response
    from gnc.vehicle import PlantModel, engine_geometry

    veh_cfg = VehicleConfig()
    geom = engine_geometry(veh_cfg)
    arms = PlantModel.nominal(geom.n).effectiveness(geom)[1:3]
    resp = attitude_impulse_response(ControlConfig(), veh_cfg.inertia_full_kgm2[1], 0.01, 450)
    base = design(1.5, 0.3, starts=2)
    veh = design(1.5, 0.3, starts=2, objective="vehicle", moment_arms=arms,
                 attitude_response=resp)
    mat = response_matrix(resp, base.signals.shape[1], 0.01)
    before = attitude_peaks(base.signals, arms, mat).max()
    after = attitude_peaks(veh.signals, arms, mat).max()
    assert after < 0.7 * before, (before, after)
    assert max(i.rpf for i in veh.inputs) <= 1.45 + 1e-6
    with pytest.raises(DesignError, match="attitude_response"):
        design(1.5, 0.3, starts=1, objective="vehicle", moment_arms=arms,
               attitude_response=resp[:100])


def _rpf_inclusive(d):
    """RPF of each input on t = 0:dt:T (both ends), the grid SIDPAC reports on."""
    from design.multisine import rpf

    t = np.arange(int(round(d.T_s * d.fs_hz)) + 1) / d.fs_hz
    return np.array([rpf((i.amplitudes[:, None] * np.sin(
        2 * np.pi * i.freqs_hz[:, None] * t + i.phases_rad[:, None])).sum(0))
        for i in d.inputs])


# Per input, mkmsswp's procedure on GNU Octave 7.3's own fminsearch
# (`octave --eval "mkmsswp_procedure(T);"` in benchmarks/octave), RPF on t = 0:dt:T.
OCTAVE_RPF = {1.5: [1.186006, 1.388886, 1.090797, 1.387566, 1.342997, 1.381290, 1.106849,
                    1.416272],
              4.0: [1.211573, 1.238927, 1.045799, 1.245365, 1.244272, 1.248361, 1.022004,
                    1.204760]}


@pytest.mark.parametrize("T,sidpac_worst,sidpac_median", [(1.5, 1.416, 1.362),
                                                          (4.0, 1.248, 1.225)])
def test_simplex_is_mkmsswps_procedure(T, sidpac_worst, sidpac_median):
    """The paper's route at its best: SIDPAC mkmsswp's restarts with zero-crossing shifts,
    on Octave fminsearch's simplex. Its worst and median RPF over the 8 inputs are SIDPAC's
    own figures (run in GNU Octave, quoted by the estimation-fidelity issue) to 0.005, and
    every input ends where the same procedure on Octave's fminsearch ends (to 1e-4: the
    50 chained restarts follow the same path, not merely a path as good)."""
    d = design(T, 0.05, method="simplex")
    vals = _rpf_inclusive(d)
    assert abs(np.median(vals) - sidpac_median) < 0.005, np.median(vals)
    assert abs(vals.max() - sidpac_worst) < 0.005, vals.max()
    np.testing.assert_allclose(vals, OCTAVE_RPF[T], atol=1e-4)
