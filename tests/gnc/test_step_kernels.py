"""The flight-software step's compiled last lines (gnc.step_kernels) against numpy."""

import numpy as np
import pytest

from gnc.step_kernels import flown_throttles, pairwise_sum, tail


@pytest.mark.parametrize("n", range(1, 41))
def test_the_pairwise_sum_is_numpys_sum_to_the_bit(n):
    """numpy sums eight partial sums from eight elements on; a plain running sum misses
    its last bit on about half of these vectors of mixed magnitude (n >= 8)."""
    rng = np.random.default_rng(n)
    misses = 0
    for _ in range(400):
        a = rng.standard_normal(n) * 10.0 ** rng.integers(-3, 6, n)
        assert pairwise_sum(a) == float(a.sum())
        running = 0.0
        for x in a.tolist():
            running += x
        misses += running != float(a.sum())
    if n >= 8:
        assert misses > 50  # the order matters on these vectors: the check has teeth


def _reference(lit, solution, lower, upper, flow):
    throttle = np.where(lit, solution, 0.0)
    flown = np.minimum(np.maximum(throttle, lower), upper)
    return throttle, flown, float((flown * flow).sum())


def test_the_tail_is_numpys_where_clip_and_sum_to_the_bit():
    """Random lit sets, throttles inside, below and above the range, NaN and infinite
    solutions and bounds, signed zeros: the same arrays and flow, bit for bit."""
    rng = np.random.default_rng(5)
    specials = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0])
    for trial in range(3000):
        n = (6, 8)[trial % 2]
        lit = rng.random(n) < 0.8
        solution = rng.uniform(-0.3, 1.3, n)
        lower = np.where(lit, rng.uniform(0.0, 0.4, n), 0.0)
        upper = np.where(lit, rng.uniform(0.6, 1.0, n), 0.0)
        flow = rng.uniform(0.0, 40.0, n)
        for arr in (solution, lower, upper):
            hit = rng.random(n) < 0.05
            arr[hit] = rng.choice(specials, hit.sum())
        want = _reference(lit, solution, lower, upper, flow)
        got = tail(lit, solution, lower, upper, flow)
        for w, g in zip(want[:2], got[:2], strict=True):
            assert w.tobytes() == g.tobytes()  # NaNs and the signs of zeros included
        assert np.array_equal(want[2], got[2], equal_nan=True)
        if not np.isnan(want[2]):
            assert float(want[2]).hex() == float(got[2]).hex()


def test_the_tail_writes_only_its_outputs():
    lit = np.array([True, False, True])
    solution, lower, upper, flow = (np.array([0.5, 0.7, 1.2]), np.array([0.2, 0.0, 0.2]),
                                    np.array([1.0, 0.0, 1.0]), np.array([2.0, 3.0, 4.0]))
    before = [a.copy() for a in (solution, lower, upper, flow)]
    throttle, flown, product = np.empty(3), np.empty(3), np.empty(3)
    total = flown_throttles(lit, solution, lower, upper, flow, throttle, flown, product)
    assert throttle.tolist() == [0.5, 0.0, 1.2] and flown.tolist() == [0.5, 0.0, 1.0]
    assert total == 0.5 * 2.0 + 0.0 + 1.0 * 4.0
    for a, b in zip(before, (solution, lower, upper, flow), strict=True):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("overrides", [
    [],  # the nominal run
    ["failure.engine=3", "failure.mode=loss", "failure.time_s=20",
     "detection.method=residual"],
], ids=["nominal", "engine-3-loss"])
def test_a_flight_with_the_compiled_tail_is_the_plain_tails_to_the_bit(overrides, monkeypatch):
    """The whole flight, every logged array, with the step's compiled last lines and with
    the plain numpy lines they replace (the flight software's ``_tail`` switched off)."""
    import sim.run as run
    from sim.config import load_scenario

    scn = load_scenario(None, ["sim.max_time_s=70", *overrides])
    fast = run.Simulation(scn).run()
    build = run.build_flight_software

    def plain(*args, **kwargs):
        fsw = build(*args, **kwargs)
        assert fsw._tail is not None  # a compiled flight flies the compiled tail
        fsw._tail = None
        return fsw

    monkeypatch.setattr(run, "build_flight_software", plain)
    slow = run.Simulation(scn).run()
    assert fast.summary["touched_down"]
    for key, value in fast.history.items():
        assert np.array_equal(np.asarray(value), np.asarray(slow.history[key]),
                              equal_nan=True), key
