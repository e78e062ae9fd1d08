"""The closed-loop run: one scenario flown from the initial state to touchdown.

The loop reads like the paper's block diagram: flight software (guidance -> control ->
allocation) -> engines -> dynamics -> IMU -> flight software. Physics and the IMU step at
``sim.rate_hz``; the flight software at ``control.fsw_hz`` with a zero-order hold between.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from gnc.detection import OracleDetector
from gnc.fastmath import cross, dcm, norm
from gnc.flight_software import build_flight_software
from gnc.guidance import Phase
from gnc.planet import PlanetModel
from gnc.vehicle import engine_geometry
from sim.config import Scenario, imu_errors
from sim.dynamics import N_STATE, BodyParams, rk4_step
from sim.engines import Engines
from sim.imu import Imu
from sim.maneuvers import carried_maneuver
from sim.navigation import initial_estimate, make_navigator
from sim.radar import Radar


@dataclass(frozen=True)
class InitialState:
    """Inertial initial state and the target plane (planet-fixed at t = 0)."""

    r_m: np.ndarray
    v_mps: np.ndarray
    q: np.ndarray
    omega_radps: np.ndarray
    plane_normal: np.ndarray


def initial_state(scn: Scenario) -> InitialState:
    """Inertial state from the planet-relative ``[initial]`` section.

    The body +x axis (thrust) points against the planet-relative velocity, body +y along
    the normal of the trajectory plane.
    """
    ini, pl = scn.initial, scn.planet
    lat, lon = math.radians(ini.latitude_deg), math.radians(ini.longitude_deg)
    up = np.array([math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)])
    east = np.array([-math.sin(lon), math.cos(lon), 0.0])
    north = np.cross(up, east)
    az, gam = math.radians(ini.azimuth_deg), math.radians(ini.flight_path_angle_deg)
    v_rel = ini.speed_mps * (math.cos(gam) * (math.cos(az) * north + math.sin(az) * east)
                             + math.sin(gam) * up)
    r = (pl.radius_m + ini.altitude_m) * up
    omega = np.array([0.0, 0.0, pl.rotation_radps])
    v = v_rel + np.cross(omega, r)
    normal = np.cross(r, v_rel)
    normal /= norm(normal)
    bx = -v_rel / norm(v_rel)
    by = normal
    bz = np.cross(bx, by)
    q = Rotation.from_matrix(np.column_stack([bx, by, bz])).as_quat()
    return InitialState(r, v, q, np.zeros(3), normal)


def make_detector(scn: Scenario, geom):
    """The flight software's failure detector of ``[detection]``: the paper's oracle (the
    failure announced at its onset) or the residual test, which knows the IMU's datasheet
    noise (the scenario's IMU figures, not the simulated draw of its errors)."""
    from gnc.detection import ResidualDetector
    from gnc.vehicle import PlantModel, reference_scales

    if scn.detection.method == "oracle":
        return OracleDetector(tuple(f.time_s for f in scn.all_failures))
    veh = scn.vehicle
    errs = imu_errors(scn.imu)
    return ResidualDetector(scn.detection, PlantModel.nominal(geom.n).effectiveness(geom),
                            reference_scales(veh), veh.imu_position_m, veh.inertia_full_kgm2,
                            veh.mass_kg, 1.0 / scn.sim.rate_hz, geom.throttle_max,
                            errs["accel_noise_mps2_rthz"], errs["gyro_noise_radps_rthz"],
                            lag if isinstance(lag := scn.adaptation.engine_model_lag_s, float)
                            else 0.0, compiled=scn.sim.compiled)


def engine_lags(ed, n: int) -> np.ndarray:
    """Each engine's lag [s]: ``lag_s`` dispersed by ``lag_spread`` (1-sigma, fractional,
    drawn from ``engine_dynamics.seed``; at least a tenth of ``lag_s``)."""
    if ed.lag_spread == 0.0 or ed.lag_s == 0.0:
        return np.full(n, ed.lag_s)
    rng = np.random.default_rng(np.random.SeedSequence([ed.seed, 14]))
    return ed.lag_s * np.maximum(0.1, 1.0 + ed.lag_spread * rng.standard_normal(n))


def planet_model(scn: Scenario) -> PlanetModel:
    """The flight software's planet knowledge (here: equal to the truth)."""
    p = scn.planet
    return PlanetModel(p.mu_m3ps2, p.radius_m, p.j2, p.rotation_radps,
                       p.radius_m + scn.site.elevation_m, p.g0_mps2)


@dataclass
class RunResult:
    """A flown scenario.

    Attributes
    ----------
    summary : dict
        Touchdown and gate conditions, fuel, clipping, fallbacks (``summary.json``).
    history : dict of arrays
        Time histories at the flight-software rate (names carry units).
    """

    summary: dict
    history: dict


def _truth_kinematics(s: np.ndarray, omega_planet: np.ndarray, site_radius: float):
    """Altitude, planet-relative velocity, local up and body +x of a truth state."""
    r = s[0:3]
    rn = norm(r)
    up = r / rn
    v_rel = s[3:6] - cross(omega_planet, r)
    c = dcm(tuple(s[6:10]))
    x_b = np.array([c[0][0], c[1][0], c[2][0]])
    return rn - site_radius, v_rel, up, x_b


def conditions(s: np.ndarray, omega_planet: np.ndarray, site_radius: float) -> dict:
    """Flight conditions of a truth state, in the units of the summary."""
    h, v_rel, up, x_b = _truth_kinematics(s, omega_planet, site_radius)
    speed = norm(v_rel)
    v_up = float(v_rel @ up)
    v_h = norm(v_rel - v_up * up)
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(x_b @ up)))))
    fpa = math.degrees(math.asin(max(-1.0, min(1.0, v_up / speed)))) if speed > 1e-9 else -90.0
    return dict(altitude_m=h, speed_mps=speed, vertical_speed_mps=-v_up,
                horizontal_speed_mps=v_h, tilt_deg=tilt, fpa_deg=fpa)


class Simulation:
    """Fly one scenario: ``Simulation(scenario).run()``.

    Parameters
    ----------
    scenario : Scenario
    history : bool
        Keep the full time histories (plots, ``history.parquet``). Studies turn this off:
        the summary needs only a few scalars, and the logging is a tenth of a run.
    pointing_offset : callable, optional
        Test input ``t [s] -> rotation vector [rad]`` (body axes) added to the guidance
        direction, e.g. an attitude step.
    maneuver : MultisineDesign, optional
        The maneuver the lander carries; default: the one designed from ``[adaptation]``
        (:func:`sim.maneuvers.maneuver_for`), designed when the flight first flies it
        (:func:`sim.maneuvers.carried_maneuver`). A study hands over its stored designs.
    """

    def __init__(self, scenario: Scenario, history: bool = True, pointing_offset=None,
                 maneuver=None):
        self.scn = scenario
        self.keep_history = history
        self.pointing_offset = pointing_offset
        self.maneuver = maneuver

    def run(self) -> RunResult:
        """Fly to touchdown (or ``sim.max_time_s``) and return summary and histories."""
        scn = self.scn
        veh = scn.vehicle
        geom = engine_geometry(veh)
        init = initial_state(scn)
        planet = planet_model(scn)
        omega_p = planet.omega_vec()
        ed = scn.engine_dynamics
        engines = Engines(geom, engine_lags(ed, geom.n), scn.planet.g0_mps2,
                          failure=scn.all_failures,
                          delay_steps=int(round(ed.delay_s * scn.sim.rate_hz)),
                          rate_limit_per_s=ed.rate_limit_per_s, compiled=scn.sim.compiled)
        imu = Imu(imu_errors(scn.imu), seed=scn.imu.seed)
        params = BodyParams(scn.planet.mu_m3ps2, scn.planet.radius_m, scn.planet.j2,
                            tuple(np.asarray(veh.inertia_full_kgm2) / veh.mass_kg),
                            tuple(veh.imu_position_m), scn.sim.roll_rcs_gain_radps)
        physics = None  # the compiled physics step, or the plain parts one after another
        if scn.sim.compiled:
            from sim import compiled

            physics = compiled.FusedPhysics(engines, imu, compiled.pack_params(params))
        step, body = rk4_step, params
        maneuver = self.maneuver if self.maneuver is not None else carried_maneuver(scn)
        detector = make_detector(scn, geom)
        est = initial_estimate(scn, init.r_m, init.v_mps, init.q, init.omega_radps)
        fsw = build_flight_software(veh, scn.guidance, scn.control, scn.allocation,
                                    scn.adaptation, planet, *est, init.plane_normal,
                                    imu_dt_s=1.0 / scn.sim.rate_hz, maneuver=maneuver,
                                    detector=detector,
                                    navigator=make_navigator(scn, planet, *est),
                                    compiled=scn.sim.compiled)
        # The radar is flown only for a navigator that uses it.
        radar = (Radar(scn.radar, planet.site_radius_m, omega_p, scn.sim.rate_hz)
                 if scn.radar.enabled and scn.navigation.filter != "strapdown" else None)
        fsw.pointing_offset = self.pointing_offset

        s = np.zeros(N_STATE)
        s[0:3], s[3:6], s[6:10], s[10:13], s[13] = (init.r_m, init.v_mps, init.q,
                                                    init.omega_radps, veh.mass_kg)
        dt = 1.0 / scn.sim.rate_hz
        ratio = int(round(scn.sim.rate_hz / scn.control.fsw_hz))
        n_steps = int(math.ceil(scn.sim.max_time_s / dt))
        log = _Log(self.keep_history)
        gate = None
        touchdown = None
        out = None
        clip_count = lit_count = 0
        clip_max = 0.0
        fallbacks = 0
        dry_kg = veh.mass_kg - veh.propellant_kg
        exhausted_s = None
        end_reason = "max_time"
        failure_states = {}  # truth conditions and mass when each failure began
        known_states = {}  # the same when the flight software found a stuck engine on
        # Failure times still to come, soonest last (the loop pops them as they pass).
        pending = sorted({f.time_s for f in scn.all_failures if f.engine}, reverse=True)
        none_stuck = np.zeros(geom.n, bool).tobytes()
        for k in range(n_steps):
            t = k * dt
            while pending and pending[-1] <= t:
                failure_states[pending.pop()] = dict(
                    mass_kg=float(s[13]), **conditions(s, omega_p, planet.site_radius_m))
            fsw_step = k % ratio == 0
            if fsw_step:
                out = fsw.step(clock_s=t)
                fallbacks += out.allocation.fallback
                # numpy's reductions cost a microsecond each on 8 engines; bytes do not.
                if fsw.unshuttable.tobytes() != none_stuck:
                    for i in np.flatnonzero(fsw.unshuttable):
                        if int(i) + 1 not in known_states:
                            known_states[int(i) + 1] = dict(
                                time_s=t, mass_kg=float(s[13]),
                                **conditions(s, omega_p, planet.site_radius_m))
                if gate is None and out.guidance.phase == Phase.VERTICAL_DESCENT:
                    gate = dict(time_s=t, **conditions(s, omega_p, planet.site_radius_m))
            left_kg = float(s[13]) - dry_kg  # propellant
            if physics is not None:
                # The engines' output is read only on flight-software steps.
                eng, s_new, dv, dth, finite, r_new = physics.step(
                    s, out.throttle, out.lit, t, dt, left_kg, fsw_step)
            else:
                eng = engines.step(out.throttle, out.lit, t, dt, propellant_kg=left_kg)
                s_new = step(s, dt, eng.force_b, eng.moment_b, eng.mdot_kgps, body)
                finite = bool(np.isfinite(s_new).all())
                if finite:
                    dv, dth = imu.measure(s_new[14:17], s_new[17:20], dt)
                r_new = norm(s_new[0:3])
            if exhausted_s is None and left_kg <= 1e-6:
                exhausted_s = t
            if fsw_step:
                clip_count += np.count_nonzero(eng.clipped)
                lit_count += np.count_nonzero(out.lit)
                clip_max = max(clip_max, *eng.clip_amount.tolist())
                log.add(t, s, out, eng, omega_p, planet.site_radius_m,
                        fsw.controller.last_error, fsw.detector.statistic)
            if not finite:
                # h <= 0 is false for NaN: without this the run went on to max_time_s
                # and wrote a summary that looked valid.
                end_reason = "non_finite_state"
                break
            fsw.on_imu(dv, dth, dt)
            if radar is not None:
                for m in radar.samples(k + 1, t + dt, s_new):
                    fsw.on_radar(m)
            h_new = r_new - planet.site_radius_m
            if h_new <= 0.0:
                h_old = norm(s[0:3]) - planet.site_radius_m
                f = h_old / max(h_old - h_new, 1e-12)
                s_td = s + f * (s_new - s)
                touchdown = dict(time_s=t + f * dt, **conditions(s_td, omega_p,
                                                                 planet.site_radius_m))
                s = s_new
                end_reason = "touchdown"
                break
            s = s_new
        history = log.arrays()
        summary = _summary(scn, gate, touchdown, s, history, log.last_nav_errors(),
                           clip_count, lit_count, clip_max, fallbacks, t + dt)
        summary["end_reason"] = end_reason
        summary["end_time_s"] = float(t + dt)
        summary["propellant_exhausted"] = exhausted_s is not None
        summary["propellant_exhausted_time_s"] = (float(exhausted_s) if exhausted_s is not None
                                                  else float("nan"))
        summary.update(_identification(scn, fsw, geom))
        summary.update(_detection(scn, fsw))
        summary.update(_navigation(scn, fsw, imu, radar))
        summary["failure_states"] = [dict(time_s=float(t_f), **st)
                                     for t_f, st in sorted(failure_states.items())]
        # A landing is its own proof that one exists: the point-mass bound (a few tenths
        # of a second) is worked out only for a flight that did not land.
        bound = None if summary["landed"] else point_mass_share(
            scn, geom, failure_states, planet.surface_gravity_mps2)
        summary["point_mass_thrust_share"] = math.nan if bound is None else bound[0]
        summary["infeasible_reason"] = infeasible_reason(scn, geom, failure_states,
                                                         planet.surface_gravity_mps2, bound)
        summary["infeasible_when_known_reason"] = infeasible_when_known(
            scn, geom, known_states, planet.surface_gravity_mps2)
        return RunResult(summary, history)


def theta_true(scn: Scenario, geom, shut=None) -> np.ndarray:
    """The paper's 11 (n + 3) true parameters of the failed vehicle (Eq. 23c).

    A stuck engine does not respond to its command (efficiency 0) and its full thrust
    shows up in the biases, as the model form of Eq. 10 implies, unless it was shut
    (``shut`` (n,) bool: engines off over the estimate's window) and can be: a maneuver
    flown again after the shut-down sees no stuck thrust (measured against the stuck
    plant, such estimates read a fit error of 0.8).
    """
    from gnc.vehicle import PlantModel, reference_scales

    # The design knowledge of the failure mode, held to the simulated wrench by a test.
    return PlantModel.after_failures(scn.all_failures, geom, reference_scales(scn.vehicle),
                                     shut).theta_all()


def _identification(scn: Scenario, fsw, geom) -> dict:
    from sysid import fit_error

    ad = fsw.adaptation
    out = dict(adaptation_status=ad.status, maneuvers=ad.maneuvers,
               adopted_from_isolation=fsw.adopted_from_isolation,
               repeated_maneuvers=fsw.repeated_maneuvers, ceiling_trims=fsw.ceiling_trims,
               bounded_refits=fsw.bounded_refits, leg_set_changes=fsw.leg_set_changes,
               gate_set_changes=fsw.gate_set_changes,
               relit_engines=fsw.relit_engines, restored_engines=fsw.restored_engines,
               rejected_estimates=fsw.rejected_estimates,
               braking_plans=fsw.guidance.braking_plans,
               unconfirmed_lockouts=fsw.unconfirmed_lockouts,
               maneuver_restarts=ad.restarts, locked_out_engines=[
        int(i) + 1 for i in np.nonzero(fsw.locked_out)[0]],
               unshuttable_engines=[int(i) + 1 for i in np.nonzero(fsw.unshuttable)[0]],
               turn_engines_off=[int(i) + 1 for i in np.nonzero(fsw.turn_off)[0]],
               terminal_burn=bool(getattr(fsw.guidance, "terminal", False)),
               vd_overspeed_braking=bool(getattr(fsw.guidance, "vd_braking", False)))
    fit = getattr(ad, "lag_fit", None)
    out.update(engine_lag_model=("estimate" if ad.estimate_lag
                                 else float(scn.adaptation.engine_model_lag_s)),
               engine_lag_estimate_s=None if fit is None else fit.lag_s,
               engine_lag_std_err_s=None if fit is None else fit.lag_std_err_s,
               engine_lag_status=None if fit is None else fit.status,
               engine_delay_estimate_s=None if fit is None else fit.delay_s,
               engine_delay_std_err_s=None if fit is None else fit.delay_std_err_s,
               engine_delay_status=None if fit is None else fit.delay_status,
               engine_lags_estimate_s=None if fit is None or fit.lags_s is None
               else list(fit.lags_s),
               control_compensated_lag_s=float(fsw.controller.engine_lag_s),
               closed_loop_lag_windows=ad.closed_loop_windows)
    if ad.result is not None:
        truth = theta_true(scn, geom, shut=~ad.lit_over_window)
        out.update(theta_hat=ad.result.theta_all.tolist(), theta_true=truth.tolist(),
                   theta_std_err=np.concatenate([ad.result.std_err,
                                                 ad.result.bias_std_err]).tolist(),
                   fit_error=fit_error(ad.result.theta_all, truth),
                   identified_engine=int(np.argmin(ad.result.theta)) + 1,
                   slsfd_covariance=ad.result.covariance)
    return out


def infeasible_reason(scn: Scenario, geom, failure_states: dict, gravity_mps2: float,
                      bound: tuple | None = None):
    """Why no landing exists for this scenario's failures, or None.

    ``bound``: :func:`point_mass_share`'s answer, if worked out (a share above
    ``1 + NO_LANDING_MARGIN`` says no landing exists when the bounds below do not).

    A stuck engine that cannot shut down must be balanced by the others; every set that
    can still steer around it (:func:`gnc.feasibility.steering_sets`: both ways about
    both axes) then gives more thrust than the weight, so the vehicle can only decelerate,
    at no less than ``a_min`` upright. From the state when it stuck (height ``h``, speed
    ``v``) a landing needs the speed still above the envelope's least vertical speed on
    reaching the ground at that least deceleration: ``v^2 >= v_min^2 + 2 a_min h``. Below
    that it stops above the ground and climbs whatever is done (tilting away thrust would
    build up horizontal speed beyond the envelope). Where a hover is possible there is no
    limit. This is the bound for a flight software that knew at once.
    """
    for f in scn.all_failures:
        if f.mode != "stuck" or f.can_shut_down or f.time_s not in failure_states:
            continue
        why = _no_landing(scn, geom, f.engine, failure_states[f.time_s], gravity_mps2,
                          _lost_besides(scn, f.engine))
        if why:
            return f"engine {f.engine} stuck at {f.time_s:g} s and cannot shut: {why}"
    return _no_steering(scn, geom) or _no_stop(scn, geom, failure_states, gravity_mps2) or \
        _no_point_mass_landing(bound)


# A point-mass landing's least share above 1 by more than this says no landing exists: the
# intervals' restriction (0.15 % against the closed form of an upright braking), the planet's
# rotation left out, and a moment's unbalanced excess of thrust are inside it.
NO_LANDING_MARGIN = 0.02


def _no_point_mass_landing(bound: tuple | None):
    if bound is None or not bound[0] > 1.0 + NO_LANDING_MARGIN:
        return None
    share, top_n, time_s, st = bound
    need = "more than the propellant gives" if not math.isfinite(share) else \
        f"{100.0 * share:.0f} % of it"
    return (f"from the state at {time_s:g} s ({st['altitude_m']:.0f} m, "
            f"{st['vertical_speed_mps']:.1f} m/s down, {st['horizontal_speed_mps']:.1f} "
            f"m/s across) the failures leave {top_n / 1e3:.0f} kN balanced; a point mass "
            f"that turns at once needs {need} to land (sim.landing_bound): no landing "
            "exists")


def point_mass_share_of(scn: Scenario, summary: dict) -> float:
    """:func:`point_mass_share` of a flown scenario from its summary's
    ``failure_states`` (NaN where it has none): for a study that wants the bound of the
    flights that landed too."""
    states = {float(st["time_s"]): {k: v for k, v in st.items() if k != "time_s"}
              for st in summary.get("failure_states") or ()}
    got = point_mass_share(scn, engine_geometry(scn.vehicle), states,
                           planet_model(scn).surface_gravity_mps2)
    return math.nan if got is None else float(got[0])


def point_mass_share(scn: Scenario, geom, failure_states: dict, gravity_mps2: float):
    """The least share of the balanced thrust the failures leave with which a point mass
    that turns at once lands from the truth state at the last failure
    (:func:`sim.landing_bound.least_share`), as ``(share, balanced thrust [N], failure
    time [s], state)``; None without an engine failure in flight, or with an engine that
    cannot shut (:func:`_no_landing` is its bound).

    The thrust is the most the engines still working give with zero pitch and yaw moment
    (lost engines out, stuck ones too, as the flight software shuts them, partial ones at
    their share); the mass falls no faster
    than at its full flow at the lowest specific impulse among them, and the velocity
    change is the rocket equation's at the highest down to the dry mass; gravity is the
    failure height's (the least on the way down)."""
    from sim.landing_bound import least_share

    fs = [f for f in scn.all_failures if f.engine and f.time_s in failure_states]
    if not fs or any(f.mode == "stuck" and not f.can_shut_down for f in scn.all_failures):
        return None
    last = max(f.time_s for f in fs)
    lit, top = _balanced_after(scn, geom, last)
    st = failure_states[last]
    if not len(lit) or st["altitude_m"] <= 0.0:
        return None
    if not np.isfinite(top) or top <= 0.0:
        return None  # nothing balances: _no_steering's to say
    g0 = scn.planet.g0_mps2
    m0 = st["mass_kg"]
    dry = scn.vehicle.mass_kg - scn.vehicle.propellant_kg
    h = st["altitude_m"]
    g = _gravity_at(scn, gravity_mps2, h)
    td = scn.touchdown
    got = least_share(h, st["horizontal_speed_mps"], st["vertical_speed_mps"], top / m0,
                      top / (float(np.min(geom.isp_s[lit])) * g0) / m0, g,
                      td.vertical_speed_min_mps, td.vertical_speed_max_mps,
                      td.horizontal_speed_max_mps,
                      dv_budget_mps=float(np.max(geom.isp_s[lit])) * g0 * math.log(m0 / dry),
                      dry_fraction=dry / m0)
    return got.share, float(top), float(last), st


def _no_stop(scn: Scenario, geom, failure_states: dict, gravity_mps2: float):
    """Why the thrust a failure leaves cannot stop the fall in time, or None.

    From the truth state when each failure began (engines that cannot shut aside: their
    bound is :func:`_no_landing`'s), the vehicle brakes upright at the most the engines
    still working give with zero pitch and yaw moment (each anywhere from shut to full:
    :func:`gnc.feasibility.balanced_range`), its mass falling at that full flow at the
    lowest specific impulse among them, under the gravity of the failure's height (the
    least on the way down). No history does better on the vertical: any other spends
    thrust across or less of it, and its mass is no smaller. If even this
    meets the ground faster than the envelope's ``vertical_speed_max_mps``, no landing
    exists (engines 1 and 2 lost at 25 and 45 s: the four of the six left that balance
    give 400 kN, and from 170 m at 47.5 m/s down they meet the ground at 10.8 m/s)."""

    td = scn.touchdown
    if any(f.mode == "stuck" and not f.can_shut_down for f in scn.all_failures):
        return None
    g0 = scn.planet.g0_mps2
    for f in sorted(scn.all_failures, key=lambda f: f.time_s):
        st = failure_states.get(f.time_s)
        if not f.engine or st is None:
            continue
        lit, top = _balanced_after(scn, geom, f.time_s)
        if not len(lit):
            return f"engine {f.engine} at {f.time_s:g} s: no engine left, no landing exists"
        if not np.isfinite(top) or top <= 0.0:
            continue  # nothing balances: _no_steering's to say
        h = max(st["altitude_m"], 0.0)
        g = _gravity_at(scn, gravity_mps2, h)
        v_ground = _upright_braking_ground_speed(
            h, st["vertical_speed_mps"], st["mass_kg"], top,
            float(np.min(geom.isp_s[lit])) * g0, g, td.vertical_speed_max_mps)
        if v_ground is not None:
            return (f"engine {f.engine} at {f.time_s:g} s leaves {top / 1e3:.0f} kN "
                    f"balanced: braking upright at all of it from {st['altitude_m']:.0f} m "
                    f"and {st['vertical_speed_mps']:.1f} m/s down, the vehicle meets the "
                    f"ground at {v_ground:.1f} m/s (the envelope: "
                    f"{td.vertical_speed_max_mps:g}): no landing exists")
    return None


def _balanced_after(scn: Scenario, geom, time_s: float):
    """``(lit, top)``: the engines the failures up to ``time_s`` [s] leave working (lost
    and stuck ones out, partial ones at their share; 0-based) and the most thrust [N]
    they give with zero pitch and yaw moment (NaN where nothing balances; no engines
    left: an empty ``lit``)."""
    from gnc.feasibility import balanced_range

    eff = np.ones(geom.n)
    for e in scn.all_failures:
        if e.time_s <= time_s and e.engine:
            eff[e.engine - 1] = e.efficiency if e.mode == "partial" else 0.0
    lit = np.flatnonzero(eff > 0.0)
    if not len(lit):
        return lit, math.nan
    q = geom.arms * geom.max_thrust_n * eff
    _, top = balanced_range(q, lit, np.zeros(geom.n), geom.throttle_max, lowest=False)
    return lit, top


def _gravity_at(scn: Scenario, surface_gravity_mps2: float, h_m: float) -> float:
    """Gravity [m/s^2] at height ``h_m`` [m] (the inverse square of the distance)."""
    r = scn.planet.radius_m
    return surface_gravity_mps2 * (r / (r + h_m)) ** 2


def _upright_braking_ground_speed(h_m: float, v_down_mps: float, mass_kg: float,
                                  thrust_n: float, exhaust_mps: float, g_mps2: float,
                                  v_max_mps: float, dt_s: float = 0.005):
    """Speed down [m/s] at which braking upright at ``thrust_n`` from height ``h_m`` and
    ``v_down_mps`` meets the ground, or None if it slows to ``v_max_mps`` above it (mass
    falling at the full flow, gravity constant). The velocity is the rocket equation's
    closed form; the height its integral on a fine grid (trapezoids)."""
    if h_m <= 0.0:
        return v_down_mps if v_down_mps > v_max_mps else None
    mdot = thrust_n / exhaust_mps
    t_end = 0.999 * mass_kg / mdot  # the mass never reaches zero
    n = int(min(t_end, 600.0) / dt_s) + 1
    t = np.arange(n) * dt_s
    v = v_down_mps + g_mps2 * t + exhaust_mps * np.log1p(-mdot * t / mass_kg)
    fallen = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt_s)])
    slow = np.flatnonzero(v <= v_max_mps)
    ground = np.flatnonzero(fallen >= h_m)
    if not len(ground) or (len(slow) and slow[0] <= ground[0]):
        return None
    i = int(ground[0])  # > 0: h > 0 at the start
    f = (h_m - fallen[i - 1]) / max(fallen[i] - fallen[i - 1], 1e-12)
    return float(v[i - 1] + f * (v[i] - v[i - 1]))


def _lost_besides(scn: Scenario, engine: int = 0) -> tuple[int, ...]:
    """0-based engines the failures other than ``engine``'s (0: all of them) take out
    (lost, or stuck and shut): no leg flies on them. A partial engine is not out."""
    return tuple(sorted(f.engine - 1 for f in scn.all_failures if f.engine != engine and (
        f.mode == "loss" or (f.mode == "stuck" and f.can_shut_down))))


def _no_steering(scn: Scenario, geom):
    """Why the engines the failures leave cannot fly the vehicle (no set of them balances
    and steers both ways about both axes: :func:`gnc.feasibility.steerable_set`), or None.
    Engines lost and stuck ones that shut are out; partial ones count at their share. An
    engine that cannot shut is :func:`infeasible_reason`'s own bound."""
    from gnc.feasibility import steerable_set

    fs = scn.all_failures
    if not fs or any(f.mode == "stuck" and not f.can_shut_down for f in fs):
        return None
    out = _lost_besides(scn)
    eff = np.ones(geom.n)
    for f in fs:
        if f.mode == "partial":
            eff[f.engine - 1] = f.efficiency
    if steerable_set(geom, out, eff) is not None:
        return None
    return (f"engines {[k + 1 for k in out]} out: no set of the engines left balances and "
            "can still steer both ways about both axes (a set on a line gives no moment "
            "about it): no controlled flight, no landing exists")


def infeasible_when_known(scn: Scenario, geom, known_states: dict, gravity_mps2: float):
    """The bound of :func:`infeasible_reason` from the state when the flight software
    found the stuck engine still pushing (``known_states``: engine -> truth conditions,
    mass and time), or None. A detector needs time to see a failure and a shut-down
    command time to show that the engine does not stop; near the gate the gravity turn
    brakes hard meanwhile, and a landing that existed at the failure may be gone."""
    for engine, st in sorted(known_states.items()):
        why = _no_landing(scn, geom, engine, st, gravity_mps2, _lost_besides(scn, engine))
        if why:
            return f"engine {engine} found unshuttable at {st['time_s']:.2f} s: {why}"
    return None


def _no_landing(scn: Scenario, geom, engine: int, st: dict, gravity_mps2: float, out=()):
    from gnc.feasibility import steering_sets

    td = scn.touchdown
    front = steering_sets(geom, engine, out=out)
    if not front:
        return "no set of the others can steer around it"
    lit, least_n, _ = front[0]
    a_min = least_n / st["mass_kg"] - gravity_mps2
    if a_min <= 0.0:
        return None  # it can hover: no limit
    v, h = st["speed_mps"], max(st["altitude_m"], 0.0)
    if v * v >= td.vertical_speed_min_mps ** 2 + 2.0 * a_min * h:
        return None
    stop_m = h - max(v * v - td.vertical_speed_min_mps ** 2, 0.0) / (2.0 * a_min)
    return (f"the least thrust that still steers both ways ({least_n / 1e3:.0f} kN, engines "
            f"{list(lit)} against it) decelerates {a_min:.2f} m/s^2 upright; at {v:.1f} m/s "
            f"and {h:.1f} m the vehicle is below {td.vertical_speed_min_mps:g} m/s "
            f"{stop_m:.1f} m above the ground: no landing exists")


def _navigation(scn: Scenario, fsw, imu, radar) -> dict:
    """The navigator, its radar use and (for a filter) its bias estimates at the end."""
    nav = fsw.nav
    out = dict(navigation_filter=scn.navigation.filter,
               imu_accel_bias_mps2=imu.accel_bias.tolist(),
               imu_gyro_bias_radps=imu.gyro_bias.tolist())
    if hasattr(nav, "updates"):
        out.update(radar_altimeter_updates=nav.updates["altimeter"],
                   radar_velocimeter_updates=nav.updates["velocimeter"],
                   radar_refused_beams=sum(nav.refused.values()),
                   nav_accel_bias_estimate_mps2=nav.bias_accel_mps2.tolist(),
                   nav_gyro_bias_estimate_radps=nav.bias_gyro_radps.tolist(),
                   radar_altimeter_bias_m=None if radar is None else radar.alt_bias)
    return out


def _detection(scn: Scenario, fsw) -> dict:
    """Detection outcome: when, what was named, and whether it was a false alarm."""
    fails = scn.all_failures
    fail = fails[0] if fails else scn.failure  # the first failure (detection delays)
    seen = fsw.detections + list(getattr(fsw.detector, "monitored", []))
    det = min(seen, key=lambda d: d.time_s) if seen else None
    out = dict(detection_method=scn.detection.method,
               detection_threshold=float(fsw.detector.threshold),
               detection_time_s=None if det is None else float(det.time_s),
               detection_delay_s=None, detected_engine=None if det is None else det.engine,
               detected_mode=None if det is None else det.mode,
               false_alarm=bool(det is not None and (not fail.engine
                                                      or det.time_s < fail.time_s)),
               detections=len(seen),
               detection_times_s=[float(d.time_s) for d in sorted(seen, key=lambda d: d.time_s)],
               detection_max_statistic=float(getattr(fsw.detector, "max_statistic", 0.0)),
               detection_crossings=[[lv, t] for lv, t in sorted(
                   getattr(fsw.detector, "crossings", {}).items())])
    if det is not None and fail.engine and det.time_s >= fail.time_s:
        out["detection_delay_s"] = float(det.time_s - fail.time_s)
    out["detection_isolated"] = bool(det is not None and fail.engine
                                     and det.engine == fail.engine)
    return out


def _summary(scn, gate, td, s, hist, nav_errors, clip_count, lit_count, clip_max, fallbacks,
             t_end):
    env = scn.touchdown
    nan = float("nan")
    out = dict(touched_down=td is not None)
    if td is not None:
        landed = (env.vertical_speed_min_mps <= td["vertical_speed_mps"]
                  <= env.vertical_speed_max_mps
                  and td["horizontal_speed_mps"] < env.horizontal_speed_max_mps
                  and td["tilt_deg"] < env.tilt_max_deg)
    else:
        landed = False
    out["landed"] = bool(landed)
    g = gate or {}
    t = td or {}
    out.update(
        touchdown_speed_mps=t.get("speed_mps", nan),
        touchdown_vertical_speed_mps=t.get("vertical_speed_mps", nan),
        touchdown_horizontal_speed_mps=t.get("horizontal_speed_mps", nan),
        touchdown_pitch_deg=t.get("tilt_deg", nan),
        touchdown_fpa_deg=t.get("fpa_deg", nan),
        vd_start_time_s=g.get("time_s", nan),
        vd_start_altitude_m=g.get("altitude_m", nan),
        vd_start_speed_mps=g.get("speed_mps", nan),
        vd_start_pitch_deg=g.get("tilt_deg", nan),
        vd_start_fpa_deg=g.get("fpa_deg", nan),
        vd_start_horizontal_speed_mps=g.get("horizontal_speed_mps", nan),
        fuel_used_kg=float(scn.vehicle.mass_kg - s[13]),
        flight_time_s=float(t.get("time_s", t_end)),
        throttle_clip_fraction=clip_count / max(lit_count, 1),
        throttle_clip_max=clip_max,
        allocator_fallbacks=int(fallbacks),
        allocation_backend=scn.allocation.backend,
    )
    gt = hist["phase"] == int(Phase.GRAVITY_TURN)
    if gt.any():
        out["gt_guidance_throttle_min"] = float(hist["guidance_throttle"][gt].min())
        out["gt_guidance_throttle_max"] = float(hist["guidance_throttle"][gt].max())
    out.update(nav_errors)
    return {k: (float(v) if isinstance(v, (np.floating,)) else v) for k, v in out.items()}


class _Log:
    """Time histories at the flight-software rate, kept in lists until the end.

    Without ``full`` (studies) only what the summary reads is kept: time, the guidance
    throttle and the phase at every step, and the navigation errors of the last step
    (worked out once at the end, the same arithmetic as a full log's last row).
    """

    def __init__(self, full: bool = True):
        self.rows: dict[str, list] = {}
        self.full = full
        self._time, self._throttle, self._phase = [], [], []
        self._last = None  # (truth state, flight-software output) of the last step

    def _put(self, key, value):
        self.rows.setdefault(key, []).append(value)

    @staticmethod
    def _nav_errors(s, out) -> tuple[float, float, float]:
        return (norm(out.nav.r_m - s[0:3]), norm(out.nav.v_mps - s[3:6]),
                norm(out.nav.r_m) - norm(s[0:3]))

    def last_nav_errors(self) -> dict:
        """Position [m], velocity [m/s] and altitude [m] errors of the navigated state
        at the last logged step (NaN if none was)."""
        keys = ("nav_position_error_m", "nav_velocity_error_mps", "nav_altitude_error_m")
        if self._last is None:
            return dict.fromkeys(keys, float("nan"))
        return dict(zip(keys, (float(e) for e in self._nav_errors(*self._last)), strict=True))

    def add(self, t, s, out, eng, omega_p, site_radius, pointing_error,
            detection_statistic=0.0):
        self._time.append(t)
        self._throttle.append(out.guidance.throttle)
        self._phase.append(int(out.guidance.phase))
        self._last = (s, out)
        if not self.full:
            return
        pos, vel, alt = self._nav_errors(s, out)
        self._put("nav_position_error_m", pos)
        self._put("nav_velocity_error_mps", vel)
        self._put("nav_altitude_error_m", alt)
        c = conditions(s, omega_p, site_radius)
        for key, v in c.items():
            self._put(key, v)
        self._put("thrust_elevation_deg", 90.0 - c["tilt_deg"])
        self._put("mass_kg", s[13])
        self._put("thrust_n", float(eng.thrust_n.sum()))
        self._put("throttle_cmd", out.throttle.copy())
        self._put("throttle", eng.throttle.copy())
        self._put("engine_thrust_n", eng.thrust_n.copy())
        self._put("moment_cmd_nm", out.moment_cmd_nm[1:].copy())
        self._put("moment_nm", eng.moment_b[1:].copy())
        self._put("omega_radps", s[10:13].copy())
        self._put("pointing_error_rad", pointing_error[1:].copy())
        # Angle between true and navigated attitude: 2 acos |<q_true, q_nav>|.
        dot = min(1.0, abs(float(np.dot(s[6:10], out.nav.q))))
        self._put("nav_attitude_error_deg", math.degrees(2.0 * math.acos(dot)))
        self._put("allocation_fallback", bool(out.allocation.fallback))
        self._put("detection_statistic", float(detection_statistic))

    def arrays(self) -> dict:
        base = dict(time_s=np.array(self._time), guidance_throttle=np.array(self._throttle),
                    phase=np.array(self._phase))
        return base | {k: np.array(v) for k, v in self.rows.items()}
