import math

import numpy as np
import pytest

from gnc.guidance import predict_gate_miss, solve_throttle


def test_predictor_matches_vertical_constant_thrust_analytic():
    # Vertical fall (fpa 90 deg), constant mass: v^2 = v0^2 - 2 (a - g) dh at the gate.
    v0, dh, g, m, thrust = 60.0, 500.0, 3.71, 1e4, 1e5
    thr = np.array([0.5, 0.6])
    miss = predict_gate_miss(thr, v0, math.pi / 2, dh, m, thrust, 0.0, g, 1e12, 2.5)
    a = thr * thrust / m
    v_gate = np.sqrt(np.maximum(v0**2 - 2 * (a - g) * dh, 0))
    reach = v_gate > 2.5
    np.testing.assert_allclose(miss[reach], v_gate[reach] ** 2 - 2.5**2, rtol=1e-3)


def test_solved_throttle_zeroes_the_miss():
    args = (300.0, math.radians(30), 4000.0, 40000.0, 8e5, 8e5 / (360 * 9.80665), 3.71,
            3.39e6, 2.5)
    thr = solve_throttle(lambda t: predict_gate_miss(t, *args), 0.2, 0.8, None)
    assert 0.2 < thr < 0.8
    below, above = predict_gate_miss(np.array([thr - 0.002, thr + 0.002]), *args)
    assert below > 0.0 > above  # the root is within 0.2 % throttle


def test_the_descent_levels_out_over_its_last_metres():
    """The tilt the vertical descent may ask for: vd_tilt_max_deg down to 5 m, shrinking
    linearly to 1 deg on the ground (a vehicle still tilted to null a little horizontal
    speed at touchdown is outside the envelope; the speed is not)."""
    from gnc.config import GuidanceConfig
    from gnc.guidance import Guidance
    from gnc.planet import PlanetModel

    mars = PlanetModel(4.28e13, 3.39e6, 0.0, 7e-5, 3.39e6)
    g = Guidance(GuidanceConfig(vd_tilt_max_deg=4.0), mars, np.array([0, 0, 1.0]))
    for h, deg in ((100.0, 4.0), (5.0, 4.0), (2.5, 2.5), (0.0, 1.0), (-1.0, 1.0)):
        assert math.degrees(math.atan(g._tan_tilt_max(h))) == pytest.approx(deg, abs=1e-12)
    # A terminal burn's leg may tilt up to 30 deg until 2.5 s before touchdown, and levels
    # out linearly to 3 deg 0.5 s before it, whatever the height.
    for t_go, deg in ((9.0, 30.0), (2.5, 30.0), (1.5, 3.0 + 27.0 * 0.5), (0.5, 3.0),
                      (0.0, 3.0)):
        for h in (30.0, 5.0):
            tilt = math.degrees(math.atan(g._tan_tilt_max(h, leg_time_to_go_s=t_go)))
            assert tilt == pytest.approx(deg, abs=1e-12)
    flat = Guidance(GuidanceConfig(vd_tilt_max_deg=0.5), mars, np.array([0, 0, 1.0]))
    assert math.degrees(math.atan(flat._tan_tilt_max(0.0))) == pytest.approx(0.5)


def _fly_vertical_descent(trim_time_s: float, thrust_share: float, thrust_full_n=4e5,
                          h0_m: float = 12.0, v0_mps: float = 2.5, trace=None, **cfg):
    """A point mass on a non-rotating Mars, flown from ``h0_m`` (12 m) descending at
    ``v0_mps`` (2.5 m/s) by the vertical descent, whose engines give ``thrust_share`` of
    the thrust asked (a thrust model that far off). Returns the touchdown speed [m/s] and
    the guidance's final trim [m/s^2]; ``trace`` (a list) gets (time, height, speed down)
    each step; ``cfg``: more GuidanceConfig values."""
    from gnc.config import GuidanceConfig
    from gnc.guidance import Guidance, Phase
    from gnc.navigation import NavState
    from gnc.planet import PlanetModel

    mu, radius = 4.2828e13, 3.3962e6
    mars = PlanetModel(mu, radius, 0.0, 0.0, radius)
    g = Guidance(GuidanceConfig(vd_accel_trim_time_s=trim_time_s, **cfg), mars,
                 np.array([0.0, 0.0, 1.0]))
    if h0_m > g.cfg.gate_altitude_m:
        g.phase = Phase.VERTICAL_DESCENT  # begun above the gate (a stall, a hover)
    r, v, m, dt, t = np.array([radius + h0_m, 0.0, 0.0]), np.array([-v0_mps, 0.0, 0.0]), \
        4.0e4, 0.02, 0.0
    while r[0] > radius:
        nav = NavState(t, r.copy(), v.copy(), (0.0, 0.0, 0.0, 1.0), np.zeros(3), np.eye(3))
        cmd = g.command(nav, m, thrust_full_n, 360.0)
        assert cmd.phase == Phase.VERTICAL_DESCENT
        acc = cmd.direction * cmd.thrust_n * thrust_share / m - mu * r / np.linalg.norm(r) ** 3
        r, v, t = r + v * dt + 0.5 * acc * dt ** 2, v + acc * dt, t + dt
        if trace is not None:
            trace.append((t, r[0] - radius, -v[0]))
    return float(np.linalg.norm(v)), g.vd_trim_mps2


def test_vertical_descent_trims_out_a_thrust_model_error():
    """Engines giving 8 % less than asked: the proportional loop alone (gain 1 /s) touches
    down about 0.08 g / 1 /s = 0.3 m/s fast; the acceleration trim learns the shortfall and
    lands at the descent speed. Told the truth, the trim stays near zero."""
    g_mars = 4.2828e13 / 3.3962e6 ** 2
    v_p, _ = _fly_vertical_descent(0.0, 0.92)
    assert v_p - 2.5 == pytest.approx(0.08 * g_mars / 0.92, rel=0.1)
    v_t, trim = _fly_vertical_descent(0.7, 0.92)
    assert abs(v_t - 2.5) < 0.02
    assert trim == pytest.approx(-0.08 * g_mars, rel=0.15)
    v_0, trim_0 = _fly_vertical_descent(0.7, 1.0)
    assert abs(v_0 - 2.5) < 0.005 and abs(trim_0) < 0.01


@pytest.mark.parametrize("v0_mps", [4.0, 8.0, 11.4, 13.0])
def test_a_descent_met_too_fast_brakes_to_the_descent_speed_on_the_ground(v0_mps,
                                                                          monkeypatch):
    """The gate (12.5 m) met at 4-13 m/s: the velocity loop alone (1 /s) meets the ground
    at 2.6-4.2 m/s (analytic: v = 2.5 + (v0 - 2.5) e^-t over 12.5 m), above the envelope's
    3.4 from 11.4 m/s; braking at least at the constant deceleration that ends at the
    descent speed (``gnc.guidance.VD_OVERSPEED_MPS``) lands within 0.3 m/s of 2.5 (the
    law's height is held at 0.5 m or more, so the last steps brake a little short: 2.68 m/s
    from 11.4, 2.80 from 13). The loop alone is held to the analytic speed within the 50 Hz
    step's discretisation (from 11.4 m/s: 3.70, 3.75, 3.77 at 20, 5, 1 ms; analytic 3.77)."""
    import gnc.guidance as guidance_module

    fast, _ = _fly_vertical_descent(0.0, 1.0, h0_m=12.5, v0_mps=v0_mps)
    assert abs(fast - 2.5) < 0.3
    monkeypatch.setattr(guidance_module, "VD_OVERSPEED_MPS", math.inf)
    loop, _ = _fly_vertical_descent(0.0, 1.0, h0_m=12.5, v0_mps=v0_mps)
    # x(t) = 2.5 t + (v0 - 2.5)(1 - e^-t) = 12.5, v = 2.5 + (v0 - 2.5) e^-t
    t = 1.0
    for _ in range(50):
        x = 2.5 * t + (v0_mps - 2.5) * (1.0 - math.exp(-t)) - 12.5
        t -= x / (2.5 + (v0_mps - 2.5) * math.exp(-t))
    assert loop == pytest.approx(2.5 + (v0_mps - 2.5) * math.exp(-t), abs=0.1)
    if v0_mps > 11.0:
        assert loop > 3.4


@pytest.mark.parametrize("v0_mps", [2.5, 3.4])
def test_a_descent_met_at_its_speed_is_the_velocity_loops_own(v0_mps, monkeypatch):
    """Within VD_OVERSPEED_MPS of the descent speed the braking law never acts: the same
    touchdown to the bit as with it switched off."""
    import gnc.guidance as guidance_module

    on, _ = _fly_vertical_descent(0.7, 1.0, h0_m=12.5, v0_mps=v0_mps)
    monkeypatch.setattr(guidance_module, "VD_OVERSPEED_MPS", math.inf)
    off, _ = _fly_vertical_descent(0.7, 1.0, h0_m=12.5, v0_mps=v0_mps)
    assert on == off


def test_the_descent_schedule_above_the_gate_is_its_closed_form():
    """``Guidance.descent_speed_at`` against its definition (the speed from which
    ``vd_high_decel_mps2`` ends at the descent speed at the gate altitude, capped), and
    ``descent_time_s`` against scipy's quad of 1 / speed over height; off, or at and below
    the gate, both are the constant descent's."""
    from scipy.integrate import quad

    from gnc.config import GuidanceConfig
    from gnc.guidance import Guidance
    from gnc.planet import PlanetModel

    mars = PlanetModel(4.28e13, 3.39e6, 0.0, 7e-5, 3.39e6)
    for a, v_max in ((1.0, 10.0), (2.5, 6.0), (0.3, 40.0)):
        g = Guidance(GuidanceConfig(vd_high_decel_mps2=a, vd_high_speed_max_mps=v_max), mars,
                     np.array([0, 0, 1.0]))
        for h in (-1.0, 0.0, 5.0, 12.5):
            assert g.descent_speed_at(h) == 2.5
            assert g.descent_time_s(h) == pytest.approx(max(h, 0.0) / 2.5, rel=1e-12)
        for h in (12.6, 20.0, 45.0, 90.0, 400.0):
            v = g.descent_speed_at(h)
            assert v == pytest.approx(min(v_max, math.sqrt(2.5 ** 2 + 2 * a * (h - 12.5))))
            if v < v_max:  # braking at a from v over h - 12.5 m ends at 2.5 m/s
                assert v ** 2 - 2 * a * (h - 12.5) == pytest.approx(2.5 ** 2)
            knee = 12.5 + (v_max ** 2 - 2.5 ** 2) / (2 * a)
            pace = g.descent_speed_at  # [m/s] at a height
            want = sum(quad(lambda x, f=pace: 1.0 / f(x), lo, hi, limit=200)[0]
                       for lo, hi in ((0.0, 12.5), (12.5, min(h, knee)), (min(h, knee), h)))
            assert g.descent_time_s(h) == pytest.approx(want, rel=1e-9)
    off = Guidance(GuidanceConfig(vd_high_decel_mps2=0.0), mars, np.array([0, 0, 1.0]))
    assert off.descent_speed_at(90.0) == 2.5 and off.descent_time_s(90.0) == 36.0


@pytest.mark.parametrize("h0_m,v0_mps", [(90.0, 0.0), (40.0, -4.0), (25.0, 1.0)])
def test_a_descent_begun_high_sinks_on_its_schedule_and_lands_at_its_speed(h0_m, v0_mps):
    """A vertical descent begun above the gate (hovering 90 m up, climbing 4 m/s at 40 m,
    sinking 1 m/s at 25 m: how four engines leave a hover that braked across) sinks on the
    schedule and meets the ground at the descent speed, in well under the time 2.5 m/s
    takes (90 m: 36 s, and four engines hovering burn some 40 kg/s); the speed at the gate
    altitude is within the overspeed braking's 1 m/s of 2.5. Switched off, the descent is
    the constant one, and from the gate down the two are the same to the bit."""
    from gnc.config import GuidanceConfig
    from gnc.guidance import VD_OVERSPEED_MPS, Guidance
    from gnc.planet import PlanetModel

    trace = []
    on, _ = _fly_vertical_descent(0.7, 1.0, h0_m=h0_m, v0_mps=v0_mps, trace=trace)
    assert abs(on - 2.5) < 0.1
    t_on = trace[-1][0]
    at_gate = next(v for _, h, v in trace if h <= 12.5)
    assert abs(at_gate - 2.5) < VD_OVERSPEED_MPS
    assert max(v for _, _, v in trace) <= 10.0 + 0.5
    off_trace = []
    off, _ = _fly_vertical_descent(0.7, 1.0, h0_m=h0_m, v0_mps=v0_mps, trace=off_trace,
                                   vd_high_decel_mps2=0.0)
    assert abs(off - 2.5) < 0.1
    t_off = off_trace[-1][0]
    assert t_off > (h0_m - 5.0) / 2.5
    g = Guidance(GuidanceConfig(), PlanetModel(4.28e13, 3.39e6, 0.0, 7e-5, 3.39e6),
                 np.array([0, 0, 1.0]))
    # (a climb at v0 stopped by gravity alone takes v0 / g up and as long back)
    assert t_on < g.descent_time_s(h0_m) + 2.0 + 2.0 * max(-v0_mps, 0.0) / 3.71 < t_off
    if h0_m > 60.0:
        assert t_on < 0.6 * t_off
    assert _fly_vertical_descent(0.7, 1.0, h0_m=12.5, v0_mps=3.0) == \
        _fly_vertical_descent(0.7, 1.0, h0_m=12.5, v0_mps=3.0, vd_high_decel_mps2=0.0)


def test_vertical_descent_trim_does_not_wind_up_at_full_thrust():
    """Asked for more than the engines have (throttle above the trim's range), the trim
    does not learn: the gap is a limit, not a model error."""
    _, trim = _fly_vertical_descent(0.7, 0.5, thrust_full_n=1.5e5)
    assert trim == 0.0


@pytest.mark.parametrize("ratio", [0.0, 1.1, 1.3])
def test_a_slow_vertical_descent_asks_for_no_less_than_its_floor(ratio):
    """A vehicle at rest 10 m up asks the velocity loop for 2.5 m/s^2 downward, a thrust
    under its lit set's least balanced thrust: the command is held at ``vd_floor_ratio``
    times that floor, never more than halfway from it to the weight, and with the ratio 0
    (or the floor unknown) it is the velocity loop's own."""
    from gnc.config import GuidanceConfig
    from gnc.guidance import Guidance
    from gnc.navigation import NavState
    from gnc.planet import PlanetModel

    mu, radius = 4.2828e13, 3.3962e6
    mars = PlanetModel(mu, radius, 0.0, 0.0, radius)
    cfg = GuidanceConfig(vd_floor_ratio=ratio, vd_accel_trim_time_s=0.0)
    m = 4.0e4
    nav = NavState(0.0, np.array([radius + 10.0, 0.0, 0.0]), np.zeros(3),
                   (0.0, 0.0, 0.0, 1.0), np.zeros(3), np.eye(3))
    weight = m * mu / (radius + 10.0) ** 2
    own = m * max(mu / (radius + 10.0) ** 2 - 2.5, 0.1)  # the velocity loop's ask (gain 1)
    for floor_n in (0.0, 0.4 * weight, 0.75 * weight, 0.95 * weight, 1.2 * weight):
        gd = Guidance(cfg, mars, np.array([0.0, 0.0, 1.0]))
        gd.phase = gd.phase.VERTICAL_DESCENT
        gd.balanced_floor_n = floor_n
        thrust = gd.command(nav, m, 4e5, 360.0).thrust_n
        held = min(ratio * floor_n, floor_n + 0.5 * max(weight - floor_n, 0.0))
        assert thrust == pytest.approx(max(own, held), rel=1e-9), (floor_n, ratio)
        assert thrust <= max(own, floor_n, 0.5 * (floor_n + weight)) * (1 + 1e-12)
    assert own < 0.4 * weight * 1.1  # the floor binds in every case above


def test_a_descent_met_from_a_planned_braking_steers_across_at_its_share_of_the_gain():
    """Met from a planned braking, the vertical descent's velocity loop across flies at
    ``BRAKED_VD_ACROSS_SHARE`` of ``vd_velocity_gain``: at the same state, the horizontal
    acceleration it asks for (the command's thrust across over the mass) is that share of
    the descent's own, up to its larger tilt limit (``BRAKED_VD_TILT_DEG``); the
    acceleration along the vertical is the same."""
    from gnc.config import GuidanceConfig
    from gnc.guidance import BRAKED_VD_ACROSS_SHARE, BRAKED_VD_TILT_DEG, Guidance, Phase
    from gnc.navigation import NavState
    from gnc.planet import PlanetModel

    mu, radius = 4.2828e13, 3.3962e6
    mars = PlanetModel(mu, radius, 0.0, 0.0, radius)
    m = 3.8e4
    for v_across in (0.05, 0.1, 0.2, 1.5, 3.0):  # (3 m/s: at the braked limit)
        nav = NavState(0.0, np.array([radius + 30.0, 0.0, 0.0]),
                       np.array([-2.0, v_across, 0.0]), (0.0, 0.0, 0.0, 1.0), np.zeros(3),
                       np.eye(3))
        asks = []
        for plans in (0, 1):
            gd = Guidance(GuidanceConfig(vd_accel_trim_time_s=0.0), mars,
                          np.array([0.0, 0.0, 1.0]))
            gd.phase = Phase.VERTICAL_DESCENT
            gd.braking_plans = plans
            cmd = gd.command(nav, m, 4e5, 360.0)
            asks.append(cmd.direction * cmd.thrust_n / m)
        (own, braked), gain = asks, gd.cfg.vd_velocity_gain
        assert braked[0] == pytest.approx(own[0], rel=1e-12)  # along the vertical
        want = -BRAKED_VD_ACROSS_SHARE * gain * v_across
        limit = own[0] * math.tan(math.radians(BRAKED_VD_TILT_DEG))
        assert braked[1] == pytest.approx(max(want, -limit), rel=1e-9)
        tan_own = math.tan(math.radians(gd.cfg.vd_tilt_max_deg))
        assert own[1] == pytest.approx(max(-gain * v_across, -own[0] * tan_own), rel=1e-9)
    assert BRAKED_VD_ACROSS_SHARE < 1.0


def test_a_turn_with_no_thrust_left_answers_instead_of_dividing_by_zero():
    """Every engine locked out (false alarms cascading in a flight gone wrong: the lit
    set's full thrust and specific impulse both 0): the turn's spare throttle and its
    command are still answers, a free fall's (a ZeroDivisionError ended the flight in the
    mass flow of the turn's predictor)."""
    from gnc.config import GuidanceConfig
    from gnc.guidance import Guidance, Phase
    from gnc.navigation import NavState
    from gnc.planet import PlanetModel

    mu, radius = 4.2828e13, 3.3962e6
    mars = PlanetModel(mu, radius, 0.0, 0.0, radius)
    # 900 m up, 45 m/s down and 60 m/s across: far above the gate, in the turn.
    nav = NavState(0.0, np.array([radius + 900.0, 0.0, 0.0]), np.array([-45.0, 60.0, 0.0]),
                   (0.0, 0.0, 0.0, 1.0), np.zeros(3), np.eye(3))
    plain, compiled = (Guidance(GuidanceConfig(), mars, np.array([0.0, 0.0, 1.0]),
                                compiled=c) for c in (False, True))
    directions = []
    for g in (plain, compiled):
        spare = g.turn_spare_throttle(nav, 3.6e4, 0.0, 0.0, 1.0)
        assert spare < 0.0  # short: nothing to spare
        cmd = g.command(nav, 3.6e4, 0.0, 0.0)
        assert cmd.phase == Phase.GRAVITY_TURN
        assert cmd.thrust_n == 0.0 and np.isfinite(cmd.direction).all()
        directions.append(cmd.direction)
    np.testing.assert_array_equal(*directions)  # the kernel takes the same limit


def _mars_guidance():
    from gnc.config import GuidanceConfig
    from gnc.guidance import Guidance
    from gnc.planet import PlanetModel

    mu, radius = 4.2828e13, 3.3962e6
    mars = PlanetModel(mu, radius, 0.0, 0.0, radius)
    return Guidance(GuidanceConfig(), mars, np.array([0.0, 0.0, 1.0])), radius


def test_a_planned_braking_turns_no_faster_than_its_slew_limit():
    """From the thrust axis where it begins, the braking's direction turns at most
    ``BRAKING_SLEW_DEG_S`` a second towards the plan's, reaches it and then follows it;
    a command after a gap starts from the thrust axis again."""
    from gnc.guidance import BRAKING_SLEW_DEG_S, BRAKING_SLEW_GAP_S
    from gnc.navigation import NavState

    g, radius = _mars_guidance()
    axis = np.array([1.0, 0.0, 0.0])  # body +x = inertial x: the thrust axis now
    want = np.array([math.cos(math.radians(50.0)), math.sin(math.radians(50.0)), 0.0])

    def nav(t):
        return NavState(t, np.array([radius + 500.0, 0.0, 0.0]), np.zeros(3),
                        (0.0, 0.0, 0.0, 1.0), np.zeros(3), np.eye(3))

    def angle(a, b):
        return math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b)))))

    dt, t, last = 0.02, 0.0, None
    d = g._slewed(want, nav(t))
    np.testing.assert_allclose(d, axis, atol=1e-12)  # no time has passed: where it points
    while t < 3.0:
        t += dt
        last, d = d, g._slewed(want, nav(t))
        assert abs(np.linalg.norm(d) - 1.0) < 1e-12
        assert angle(last, d) <= BRAKING_SLEW_DEG_S * dt * (1 + 1e-9) + 1e-9
        assert angle(d, axis) + angle(d, want) == pytest.approx(50.0, abs=1e-6)  # no detour
        if t < 50.0 / BRAKING_SLEW_DEG_S - dt:
            assert angle(d, axis) == pytest.approx(BRAKING_SLEW_DEG_S * t, abs=1e-6)
    np.testing.assert_allclose(d, want, atol=1e-12)  # reached, and held
    d = g._slewed(want, nav(t + 2 * BRAKING_SLEW_GAP_S))
    np.testing.assert_allclose(d, axis, atol=1e-12)


def test_a_planned_braking_slows_its_turn_to_stop_where_the_plan_points():
    """With the lit set's angular acceleration known (``turn_accel_radps2``), the braking's
    direction turns no faster than a rigid body at ``BRAKING_STOP_SHARE`` of it could stop
    in the angle left: every step's rate is within the stopping rate of the angle then left,
    the command comes to the plan's direction without passing it, and far from it turns at
    ``BRAKING_SLEW_DEG_S`` as before. Checked against a braked double integrator flown on
    the command's own rates (independent of the law's closed form)."""
    from gnc.guidance import BRAKING_SLEW_DEG_S, BRAKING_STOP_SHARE
    from gnc.navigation import NavState

    g, radius = _mars_guidance()
    g.turn_accel_radps2 = 0.5  # four engines that balance a hover, across their weak axis
    want = np.array([math.cos(math.radians(70.0)), math.sin(math.radians(70.0)), 0.0])

    def nav(t):
        return NavState(t, np.array([radius + 500.0, 0.0, 0.0]), np.zeros(3),
                        (0.0, 0.0, 0.0, 1.0), np.zeros(3), np.eye(3))

    def angle(a, b):  # (atan2: acos loses half the digits of a small angle)
        return math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b))

    dt, t = 0.02, 0.0
    d = g._slewed(want, nav(t))
    accel = BRAKING_STOP_SHARE * g.turn_accel_radps2
    rates, lefts = [], []
    while t < 6.0:
        t += dt
        last, d = d, g._slewed(want, nav(t))
        rate = angle(last, d) / dt
        left = angle(d, want)
        # No faster than the stopping rate of the angle left before the step, ...
        assert rate <= math.sqrt(2.0 * accel * angle(last, want)) * (1 + 1e-9) + 1e-12
        assert rate <= math.radians(BRAKING_SLEW_DEG_S) * (1 + 1e-9)
        # ... and never past the plan's direction (the angles add up to the step's).
        assert angle(last, want) == pytest.approx(rate * dt + left, abs=1e-9)
        rates.append(rate)
        lefts.append(left)
    assert lefts[-1] < math.radians(0.1)  # reached
    assert max(rates) == pytest.approx(math.radians(BRAKING_SLEW_DEG_S), rel=1e-9)
    # A body decelerating at ``accel`` from each step's rate stops within the angle left
    # (to the step the command itself takes: the law is a stopping rate, sampled).
    for rate, left in zip(rates, lefts, strict=True):
        assert rate * rate / (2.0 * accel) <= left + rate * dt + 1e-9
    # Unknown (0): the plain slew limit, as before.
    g2, _ = _mars_guidance()
    for k in range(121):
        d2 = g2._slewed(want, nav(k * dt))
    assert angle(d2, want) == pytest.approx(0.0, abs=1e-12)  # 70 deg at 30 deg/s: 2.33 s
    assert lefts[int(round(2.4 / dt)) - 1] > math.radians(1.0)  # with the law: later


def test_a_braking_stopped_above_the_gate_with_speed_across_brakes_on():
    """The stall rule (stopped below four gate altitudes: the vertical descent) waits while
    a planned braking has more than ``STALL_ACROSS_MPS`` across to take out: a 433 kN pair
    lost at 38 s stopped its fall 10 m above the gate plane at 60 m/s across, and the
    descent begun there met the ground at 53 m/s across. With the speed taken out, no
    plan flying, or a descent that could not sink from the hover, the rule starts the
    descent as before."""
    from gnc.braking_plan import plan_braking
    from gnc.guidance import BARE_BELOW_M, STALL_ACROSS_MPS, Phase
    from gnc.navigation import NavState

    def command(across_mps, plan, floor_share=0.5, above_gate_m=10.3):
        g, radius = _mars_guidance()
        g.descent_floor_n = floor_share * 3.95e4 * 3.71  # the descent's least thrust
        h = g.cfg.gate_altitude_m + above_gate_m
        nav = NavState(0.0, np.array([radius + h, 0.0, 0.0]),
                       np.array([0.0, across_mps, 0.0]), (0.0, 0.0, 0.0, 1.0), np.zeros(3),
                       np.eye(3))
        if plan:
            g._braking = plan_braking(above_gate_m + BARE_BELOW_M, across_mps, 0.0,
                                      g.cfg.gate_speed_mps, 3.71, 10.96, 0.0033,
                                      margin_m=0.0)
            assert g._braking is not None
            g._braking_across, g._braking_top = np.array([0.0, 1.0, 0.0]), 0.72
        cmd = g.command(nav, 3.95e4, 6.0e5, 330.0)
        return cmd.phase

    assert command(60.0, plan=True) == Phase.GRAVITY_TURN
    assert command(STALL_ACROSS_MPS * 0.75, plan=True) == Phase.VERTICAL_DESCENT
    assert command(60.0, plan=False) == Phase.VERTICAL_DESCENT
    # A descent whose engines cannot sink from a hover (their least thrust 0.96 of the
    # weight, STALL_FLOOR_SHARE 0.9): stopping to brake would strand the vehicle above
    # the gate; the stall begins the descent as before.
    assert command(60.0, plan=True, floor_share=0.96) == Phase.VERTICAL_DESCENT
    # Below the gate, the plan to the plane BARE_BELOW_M under it brakes on above that
    # plane (no plan kept the margin: the gate plane itself stopped the fall at 60 m/s
    # across); at it, the descent begins.
    assert command(60.0, plan=True, above_gate_m=-0.5 * BARE_BELOW_M) == Phase.GRAVITY_TURN
    assert command(60.0, plan=True, above_gate_m=-1.1 * BARE_BELOW_M) == \
        Phase.VERTICAL_DESCENT
    assert command(60.0, plan=False, above_gate_m=-0.5 * BARE_BELOW_M) == \
        Phase.VERTICAL_DESCENT
