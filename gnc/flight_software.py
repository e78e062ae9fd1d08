r"""The flight software as one object, stepped by the simulation like the paper's diagram:

    IMU -> navigation -> detection -> guidance -> control -> allocation -> throttles
       \-> aligned samples -> detector, adaptation (SLSFD) -> plant model

``on_imu`` runs at the IMU rate, ``step`` at the flight-software rate. The object knows
only what a lander would: its config, the planet model, the known initial state, the
maneuver it carries and the IMU samples. Its parts are passed in (:class:`FswParts`);
:func:`build_flight_software` builds the default set from config.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from gnc.adaptation import Adaptation, AdaptationConfig
from gnc.allocation import AllocationResult, Allocator
from gnc.config import AllocationConfig, ControlConfig, GuidanceConfig, VehicleConfig
from gnc.control import AttitudeController
from gnc.detection import Detection, Detector, OracleDetector
from gnc.fastmath import dcm, from_rotvec, norm
from gnc.feasibility import (
    balanced_range,
    least_turn_moment,
    leg_set_for,
    most_thrust_set,
    steering_margin_nm,
    steering_sets,
    subset_thrust_range,
    terminal_leg_set,
)
from gnc.guidance import Guidance, GuidanceCommand, Phase
from gnc.held_moment import HeldMoment
from gnc.navigation import NavState, StrapdownNavigator
from gnc.planet import PlanetModel
from gnc.thrust_trim import TurnThrustTrim
from gnc.vehicle import PlantModel, engine_geometry, reference_scales
from sysid.regressors import ImuAligner

# Time a maneuver needs beyond its length before touchdown (fit, model update, settling).
MANEUVER_MARGIN_S = 3.0
# A maneuver flown on the detector's isolation starts this long after it [s]: the model
# change steps every command, and a step at the window's start, through engines that lag
# apart, is read into the efficiencies (a 40 % engine read at 5 %; 0.1 s of settling was
# enough for lags of 0.05-0.11 s behind a 20 ms dead time).
ISOLATION_SETTLE_S = 0.3
# The turn's ceiling is worked out with the moment the attitude loop holds (HeldMoment)
# when its throttle is this close to it [-]: the linear program then runs at guidance's
# update rate, where it matters only.
CEILING_TRIM_NEAR = 0.03
# The maneuver is flown on the isolation when the turn's spare throttle is less than this
# many times what making up the maneuver's lost thrust before the gate takes.
MAKEUP_FACTOR = 2.0
# ... the spare judged with the named engine shut too when its isolated efficiency is this
# close to the lockout line or below it [-]: the estimate may lock it out.
LOCKOUT_DOUBT = 0.1
# An estimate whose efficiency of an engine lies this many standard errors, and at least
# IMPLAUSIBLE_MARGIN, outside [0, 1] cannot be the plant: the maneuver is flown again (at
# most MAX_REPEATS times). The margin is the model-form error of a good fit (healthy
# engines read 1.016 at a standard error of 0.004 with dispersed lags).
IMPLAUSIBLE_SIGMAS = 3.0
IMPLAUSIBLE_MARGIN = 0.1
MAX_REPEATS = 2
# In a terminal burn's last leg the set is changed for one that reaches lower when the
# thrust the leg needs is this share below its least, and no later than this before the
# ground [s]: engines lit 1.5-2 s from the ground, lagging 0.08 s apart behind a 0.02 s
# dead time, had not settled when it touched (5.1-7.4 deg; eight engines, stuck at 50.3
# s); changed every step, the sets chattered and tilted grid cases past 5 deg.
LEG_RESET_SHORT = 0.05
LEG_RESET_MIN_S = 2.0
# A closed-loop lag window opens no sooner than this after a detection [s]: the loop is
# still settling onto the new model (and the model may be a wrong isolation the detector
# is about to correct: engine 6 stuck in the descent, named engine 1, gave a lag of 0.042
# s against the engines' 0.08-0.1 from the 0.56 s between the two detections).
LISTEN_SETTLE_S = 1.0
# A stuck engine detected less than this before the gate is shut at once, to learn early
# whether it can be (a stuck engine that cannot shut needs a terminal burn) [s].
LATE_STUCK_S = 12.0
# The detector's hold-off after that shutdown [s]: an engine still pushing at full is a
# residual many sigma wide at once, and every tenth of a second of it costs the terminal
# burn height (the usual hold-off lets a model the loop must settle to settle).
CONFIRM_HOLDOFF_S = 0.15
# How long after a late stuck engine is shut the flight software waits to learn whether the
# shut-down took (the re-armed detector's hold-off and its own delay) before braking again.
CONFIRM_WINDOW_S = 0.35
# ... and how near the gate it must be for that wait [s, time to the gate at the detection].
# Only an engine that cannot shut gains from the wait, and only with the ground that close:
# flown without it, eight engines landed every such engine found through 0.57 s before the
# gate and none at 0.52 s (the least steering thrust stopped the vehicle above the ground),
# while a turn at its ceiling cannot make the wait's braking back: six engines' stuck engines
# that shut, found 1.6-12 s before the gate, touched down at 3.5-6.6 m/s after it and at
# 2.50-2.54 m/s without.
CONFIRM_HOLD_WITHIN_S = 1.0
# An estimate that shuts a stuck engine (its thrust in the bias) and is poor enough to fly
# again waits this long past the detector's hold-off before the repeat suspends the
# detector [s]: the re-armed detector first learns whether the shut-down took. Flown at once,
# six engines on dispersed lags (engine 6 stuck at 14.7-25.2 s, unable to shut) flew two
# repeats on a model that had it shut and learnt it was still pushing 10 s later, too late
# for the terminal burn (none landed); the shut-down is seen 0.06 s after the hold-off.
CONFIRM_SHUT_S = CONFIRM_WINDOW_S
# An engine locked out on the detector's word alone is relit when another engine is named
# this soon after [s] and the engines left without both could not hold the weight balanced:
# the first isolation named the wrong engine (see _relight_if_misnamed).
MISNAMED_WITHIN_S = 1.0
# The share of the isolation's named thrust loss that an estimate must find on another,
# measured engine (beyond 3 standard errors) for the named engine, unmeasured, to get its
# former efficiency back (FlightSoftware._restore_misnamed).
MISNAMED_SHARE = 0.5
# The gravity turn flies the healthy engines less up to TURN_SET_MAX_OFF of them when that
# steers at least TURN_SET_GAIN more thrust (gnc.feasibility.most_thrust_set): two engines
# lost side by side, the turn short of thrust, 391 kN against 335. The choice is made on
# the model's efficiencies to TURN_SET_EFF_STEP (a set is a matter of the ring's shape;
# the estimate's last digits would make every flight solve it anew).
TURN_SET_GAIN = 0.10
TURN_SET_MAX_OFF = 2
TURN_SET_EFF_STEP = 0.05


def _read_only(a: np.ndarray) -> np.ndarray:
    """``a``, no longer writable: an array held across steps and handed out each step."""
    a.flags.writeable = False
    return a


_SATURATIONS: dict[tuple, np.ndarray] = {}  # unmet axes -> the controller's flags


def _saturation(unmet_axes: tuple) -> np.ndarray:
    """The controller's saturated-axis flags [x, pitch, yaw] for the allocation's unmet
    axes (one shared read-only array per combination, not one built every step)."""
    flags = _SATURATIONS.get(unmet_axes)
    if flags is None:
        flags = _SATURATIONS[unmet_axes] = _read_only(np.array(
            [False, "My" in unmet_axes, "Mz" in unmet_axes]))
    return flags


class FswOutput(NamedTuple):
    """One flight-software step.

    Attributes
    ----------
    throttle : (n,) commanded throttles [-] (0 for engines not lit)
    lit : (n,) bool, engines commanded lit
    guidance : GuidanceCommand
    moment_cmd_nm : (3,) commanded body moment [N m]
    allocation : AllocationResult
    nav : NavState
    mass_kg : float, estimated mass
    """

    throttle: np.ndarray
    lit: np.ndarray
    guidance: GuidanceCommand
    moment_cmd_nm: np.ndarray
    allocation: AllocationResult
    nav: NavState
    mass_kg: float


@dataclass
class FswParts:
    """The flight software's parts, built by :func:`build_flight_software` from config or
    handed in (a test, a new detector, a different navigator).

    Attributes
    ----------
    navigator : StrapdownNavigator or ErrorStateKalmanFilter
    guidance : Guidance
    controller : AttitudeController
    allocator : Allocator
    adaptation : Adaptation
    detector : Detector
    aligner : ImuAligner
        Owned by the flight software: one stream of aligned samples (Eqs. 15-17) feeds
        the detector and the adaptation.
    """

    navigator: StrapdownNavigator
    guidance: Guidance
    controller: AttitudeController
    allocator: Allocator
    adaptation: Adaptation
    detector: Detector
    aligner: ImuAligner


class FlightSoftware:
    """Navigation, detection, guidance, control, allocation and adaptation of the lander.

    Parameters
    ----------
    vehicle : VehicleConfig
        The flight software's vehicle knowledge.
    parts : FswParts
    planet : PlanetModel
    fsw_dt_s : float
        Flight-software step [s].
    reset_integrator_at_gate : bool
        Zero the attitude integrator when the phase changes.
    vd_weights : (3,), optional
        Allocation row weights from the vertical descent on (``allocation.vd_weights``).
    leg_weights : (3,), optional
        The same in a terminal burn's last leg (``allocation.leg_weights``; None: the
        vertical descent's).
    braking_weights : (3,), optional
        The same while a planned braking flies in the turn (``allocation.braking_weights``;
        None: the turn's own).
    rate_limit_per_s : float
        The engines' throttle slew limit as the flight software knows it
        (``allocation.rate_limit_per_s``; 0 = none). With it the flight software models what
        the engines fly: each step's throttles stay within the slew of the last, and an
        engine it shuts keeps thrusting while it ramps down; that thrust is allocated around
        (a known bias) and is what the detector and the identification are told was flown.
    compiled : bool
        Work out the step's last lines (throttles sent and flown, propellant flow) in one
        compiled call on its common path (:mod:`gnc.step_kernels`, the same to the bit).
    """

    def __init__(self, vehicle: VehicleConfig, parts: FswParts, planet: PlanetModel,
                 fsw_dt_s: float, reset_integrator_at_gate: bool = True,
                 vd_weights=None, rate_limit_per_s: float = 0.0, leg_weights=None,
                 compiled: bool = False, braking_weights=None):
        self.vehicle = vehicle
        self.parts = parts
        self.nav = parts.navigator
        self._aided = hasattr(self.nav, "corrected")  # the filter's bias estimates to remove
        self.guidance = parts.guidance
        self.controller = parts.controller
        self.allocator = parts.allocator
        self.adaptation = parts.adaptation
        self.detector = parts.detector
        self.aligner = parts.aligner
        self.planet = planet
        self.geom = engine_geometry(vehicle)
        self.scales = reference_scales(vehicle)
        self.dt = float(fsw_dt_s)
        self.reset_integrator_at_gate = reset_integrator_at_gate
        self._tail = None  # the step's last lines compiled (gnc.step_kernels), or None
        if compiled:
            from gnc.step_kernels import tail

            self._tail = tail
        # Allocation row weights in vertical descent (None: the allocator's own throughout).
        self.vd_weights = None if vd_weights is None else np.asarray(vd_weights, float)
        self.leg_weights = self.vd_weights if leg_weights is None else \
            np.asarray(leg_weights, float)
        self._turn_weights = self.allocator.weights
        # The turn's own weights given for the braking switch it off (no swap each braking).
        self.braking_weights = None if braking_weights is None or np.array_equal(
            braking_weights, self._turn_weights) else np.asarray(braking_weights, float)
        self.plant = PlantModel.nominal(self.geom.n)
        self._nominal_plant = self.plant  # the design model, before any estimate
        self._held = np.zeros(self.geom.n)  # throttle held over the current IMU interval
        if not (math.isfinite(rate_limit_per_s) and rate_limit_per_s >= 0.0):
            raise ValueError(f"rate_limit_per_s = {rate_limit_per_s!r}: must be finite and "
                             ">= 0 1/s")
        self.slew_per_step = float(rate_limit_per_s) * self.dt  # 0: no slew model
        self._started = False  # the engines start settled on their first command
        # No check-out maneuver to fly counts as one flown (the step then skips the check).
        self._checkout_flown = self.adaptation.cfg.checkout_at_s is None
        self._terminal_leg = False
        self._leg_row = None  # the terminal leg's set as (lit, least, largest thrust [N])
        self.leg_set_changes = 0  # sets changed within the leg
        self._hold_braking_until_s = -math.inf  # a late stuck engine: not known to shut
        self._deferred_repeat = None  # (estimate, time [s]): see CONFIRM_SHUT_S
        self._repeated = None  # the estimate a repeat in flight was flown for
        self._bias_before_failure = np.zeros(3)
        self._q_eff = self.plant.effectiveness(self.geom)  # changes only with the plant model
        self._lit_set_cache = None  # (q_eff, plant, lit bytes, values): _lit_set_values
        self._bias_key, self._bias_n = None, None  # the model and its biases [N, N m]
        self.held_moment = HeldMoment(self.guidance.cfg.gt_ceiling_trim_time_s)
        self.thrust_trim = TurnThrustTrim(self.guidance.cfg.gt_thrust_trim_time_s)
        self._ceiling_trim_next_s = -math.inf  # when the trimmed ceiling is worked out next
        self.ceiling_trims = 0  # turn ceilings worked out on the held moment
        self._no_pin = _read_only(np.zeros(self.geom.n, bool))  # no engine pinned
        self.mass_kg = vehicle.mass_kg
        n = self.geom.n
        self.locked_out = np.zeros(n, bool)  # engines the flight software has shut
        # Stuck engines found not to shut: modelled lit at full thrust (a known wrench).
        self.unshuttable = np.zeros(n, bool)
        self._none_stuck = self.unshuttable.tobytes()  # no engine stuck lit
        self.terminal_set = np.ones(n, bool)  # engines lit in a terminal burn's last leg
        self.turn_off = np.zeros(n, bool)  # healthy engines the turn shuts (_choose_turn_set)
        self._turn_shuts = False  # whether turn_off shuts any: lit_engines runs every step
        self._steering_front: list = []  # the sets a terminal leg may fly (steering_sets)
        self._balanced_key = None  # (q_eff, plant, lit + stuck bytes) the balanced share is for
        self._descent_key = None  # (q_eff, descent set + lit + stuck bytes) of descent_floor_n
        self.vd_off = np.zeros(n, bool)
        self.vd_off[[e - 1 for e in vehicle.engines_off_in_vertical]] = True
        self._phase = Phase.GRAVITY_TURN
        self._interval = -1  # index of the latest IMU interval
        self._recent_held: list = []  # throttles held over the last three intervals
        self.detections: list[Detection] = []
        self.adopted_from_isolation = 0  # failures flown on the detector's word alone
        self.bounded_refits = 0  # estimates solved again with implausible engines held
        self.unconfirmed_lockouts = 0  # engines a repeat alone would have shut, held instead
        self.relit_engines = 0  # engines locked out on a misnaming and lit again
        # (engine index, detection time, its efficiency before) of the last engine locked
        # out on the detector's isolation alone, until an estimate replaces the model.
        self._isolated_lockout: tuple[int, float, float] | None = None
        # (engine index, its efficiency before, the efficiency named) of the last
        # isolation flown, until an estimate replaces the model.
        self._isolated_guess: tuple[int, float, float] | None = None
        self.restored_engines = 0  # named by the detector, found healthy by the estimate
        self.gate_set_changes = 0  # descent sets chosen again at the gate (vd_set_at_gate)
        # The set the gate would choose, looked at twice a second while a braking flies.
        self._descent_look: np.ndarray | None = None
        self._descent_look_next_s = -math.inf
        self.rejected_estimates = 0  # estimates not believed (see _adopt)
        self.repeated_maneuvers = 0  # flown again for an implausible estimate (see _adopt)
        # (engine index, throttle) held while a maneuver flies on an isolation, or None.
        self._pin: tuple[int, float] | None = None
        # Optional test input: t [s] -> rotation vector [rad], body axes, applied to the
        # guidance direction (attitude steps and doublets for flight-test-style checks).
        self.pointing_offset = None

    # -- IMU rate -------------------------------------------------------------------------
    def on_imu(self, dv_mps, dtheta_rad, dt_s: float) -> None:
        """Take one IMU sample (velocity and angle increments over ``dt_s``)."""
        self.nav.update(dv_mps, dtheta_rad, dt_s)
        if self._aided:
            # The detector and the identification take the IMU data with the navigation
            # filter's bias estimates removed (the paper smoothed the raw data instead).
            dv_mps, dtheta_rad = self.nav.corrected(dv_mps, dtheta_rad, dt_s)
        if self.plant is not self._nominal_plant and self._trimming_thrust():
            self.thrust_trim.on_imu(float(dv_mps[0]), dt_s)
        self._interval += 1
        self._recent_held.append(self._held)  # replaced each step, never written in place
        if len(self._recent_held) > 3:
            self._recent_held.pop(0)
        sample = self.aligner.push(dv_mps, dtheta_rad, self._held)
        if sample is None:
            return
        k = self._interval - 2  # the aligned sample is of interval k (five-point stencil)
        ahead = self._recent_held[1:]
        self.detector.on_sample(sample, k, self.plant, self.mass_kg, ahead=ahead)
        result = self.adaptation.on_sample(sample, k, self.mass_kg, ahead=ahead)
        if result is not None:
            self._adopt(result)
        elif self.adaptation.new_lag is not None:
            self._adopt_lag(self.adaptation.new_lag)
            self.adaptation.new_lag = None

    def on_radar(self, measurement) -> None:
        """Take one radar sample (:class:`gnc.radar_model.RadarMeasurement`); a navigator
        without aiding (the strapdown one) ignores it."""
        if hasattr(self.nav, "on_radar"):
            self.nav.on_radar(measurement)

    def _checkout(self, clock_s: float) -> None:
        """The check-out maneuver (``adaptation.checkout_at_s``): flown once, in the gravity
        turn, with the detector standing by (the maneuver is not a failure)."""
        at = self.adaptation.cfg.checkout_at_s
        if at is None or self._checkout_flown or clock_s < at:
            return
        self._checkout_flown = True
        if self.adaptation.active or self._phase != Phase.GRAVITY_TURN:
            return
        self.detector.suspended = True
        self._repeated = None
        self.adaptation.start(self.nav.time_s, self._interval + 1, self.plant.efficiency)

    def _detect(self, clock_s: float) -> None:
        det = self.detector.poll(clock_s)
        if det is None:
            return
        self.detections.append(det)
        # A closed-loop lag window open across the failure would read two plants as one
        # (engine 1 stuck at 52.5 s, inside a healthy descent's window: 0.24 s read on
        # engines that do not lag).
        self.adaptation.stop_listening()
        if det.engine is not None and det.mode in ("loss", "stuck"):
            self._relight_if_misnamed(det)
        if det.engine is not None and det.mode == "stuck" and self.locked_out[det.engine - 1]:
            # Shut, and still pushing at full thrust: it cannot be shut down.
            self._adopt_unshuttable(det.engine - 1)
            return
        if det.engine is not None and det.mode == "stuck" and \
                self._phase == Phase.GRAVITY_TURN and self._time_to_gate_s() < LATE_STUCK_S:
            # Close to the gate, whether the engine still shuts decides the descent: one
            # that cannot needs a terminal burn, and the earlier it starts the more of the
            # envelope it reaches. Shut it now and let the re-armed detector see whether it
            # still pushes (the maneuver would take that long again); an engine that shut
            # is flown on the isolation, as in the vertical descent.
            self._bias_before_failure = np.array(self.plant.bias, float)
            near_gate = self._time_to_gate_s() < CONFIRM_HOLD_WITHIN_S
            self._adopt_isolation(det, holdoff_s=CONFIRM_HOLDOFF_S)
            if near_gate:
                self._hold_braking_until_s = clock_s + CONFIRM_WINDOW_S
            return
        if det.engine is not None and self._phase == Phase.GRAVITY_TURN and \
                self._time_to_gate_s() < self.adaptation.cfg.maneuver_T_s + MANEUVER_MARGIN_S:
            # The maneuver would end at the gate, where the lit set changes under it: fly
            # the isolation at once, as in the vertical descent.
            self._adopt_isolation(det)
            return
        if det.engine is not None and self._phase == Phase.VERTICAL_DESCENT:
            # Seconds from the ground: fly on the detector's isolation (the engine and
            # mode named from the residual's direction) at once, and confirm or correct it
            # with a maneuver only if there is time for one before touchdown.
            self._adopt_isolation(det)
            if self._time_to_go_s() < self.adaptation.cfg.maneuver_T_s + MANEUVER_MARGIN_S:
                return
            self.detector.suspended = True
        # The maneuver window starts at the next IMU interval (on the isolation, once the
        # engines have settled on it); the estimate starts from the current model (an
        # engine not lit over the window keeps its value).
        self._bias_before_failure = np.array(self.plant.bias, float)
        settle = 0
        if det.engine is not None and det.mode in ("loss", "partial") and \
                self._phase == Phase.GRAVITY_TURN and self._turn_short_for_maneuver(det):
            self._fly_maneuver_on_isolation(det)
            settle = int(round(ISOLATION_SETTLE_S / self.adaptation.dt))
        self._repeated = None
        self.adaptation.start(self.nav.time_s + settle * self.adaptation.dt,
                              self._interval + 1 + settle, self.plant.efficiency)

    def _time_to_go_s(self) -> float:
        """Time to touchdown [s] if the vertical descent is flown from here (inf in the
        gravity turn, which always has time for a maneuver before the gate)."""
        if self._phase != Phase.VERTICAL_DESCENT:
            return math.inf
        return self.guidance.descent_time_s(self.planet.altitude(self.nav.state().r_m))

    def _time_to_gate_s(self) -> float:
        """Time to the gate altitude [s] at the current descent rate (0 below it)."""
        nav = self.nav.state()
        h = self.planet.altitude(nav.r_m) - self.guidance.cfg.gate_altitude_m
        return max(h, 0.0) / max(self._descent_rate_mps(nav), 1.0)

    def _descent_rate_mps(self, nav) -> float:
        """Planet-relative speed downwards [m/s] of the navigated state."""
        up = nav.r_m / math.sqrt(float(nav.r_m @ nav.r_m))
        return -float(self.planet.relative_velocity(nav.r_m, nav.v_mps) @ up)

    def _adopt_isolation(self, det, holdoff_s: float | None = None) -> None:
        """The plant model of the detector's isolation: the named engine at its remaining
        thrust (a loss or a stuck engine is locked out). ``holdoff_s``: the detector's
        hold-off after it (default its own)."""
        i = det.engine - 1
        before = float(self.plant.efficiency[i])
        eff = self._isolation_efficiency(det)
        self.plant = PlantModel(eff, np.array(self.plant.bias, float))
        self._isolated_guess = (i, before, 0.0 if det.mode in ("loss", "stuck")
                                else float(eff[i]))
        if det.mode in ("loss", "stuck") or eff[i] < self.adaptation.lockout:
            if not self.locked_out[i]:
                self._isolated_lockout = (i, det.time_s, before)
            self.locked_out[i] = True
            self.plant = PlantModel(np.where(self.locked_out, 0.0, eff), self.plant.bias)
        self._q_eff = self.plant.effectiveness(self.geom)
        self._choose_sets()
        self.adopted_from_isolation += 1
        self.detector.rearm(self.plant, holdoff_s=holdoff_s)

    def _relight_if_misnamed(self, det) -> None:
        """Light again the engine the last isolation locked out, if ``det`` names another
        engine within ``MISNAMED_WITHIN_S`` of it, no estimate has replaced the model since,
        and the engines left without both could not hold the weight with zero moment.

        Why: on lagging engines the residual's first samples can point at a neighbour (six
        engines, 0.11-0.13 s lags: engine 3 stuck in the vertical descent named engine 4;
        the detector re-armed on that model then named engine 3, and with both shut the
        four left could not balance: a 110 deg tumble). Two engines failing within a second
        are far less likely than one named wrong; where the set without both still holds
        the weight the first stays locked out, as before."""
        rec = self._isolated_lockout
        i = det.engine - 1
        if rec is None or rec[0] == i or self.locked_out[i] or \
                det.time_s - rec[1] > MISNAMED_WITHIN_S:
            return
        j, _, efficiency = rec
        rest = ~self.locked_out
        rest[i] = False
        lower = np.where(self.unshuttable, self.geom.throttle_max, self.geom.throttle_min)
        _, hi = balanced_range(self._q_eff, np.flatnonzero(rest), lower,
                               self.geom.throttle_max, lowest=False)
        nav = self.nav.state()
        weight = self.mass_kg * norm(self.planet.gravity(nav.r_m))
        if np.isfinite(hi) and hi + self._axial_bias_n() >= weight * (1.0 + HOVER_MARGIN):
            return
        self._isolated_lockout = None
        self.locked_out[j] = False
        eff = np.array(self.plant.efficiency, float)
        eff[j] = efficiency
        self.plant = PlantModel(eff, np.array(self.plant.bias, float))
        self._q_eff = self.plant.effectiveness(self.geom)
        self.relit_engines += 1

    def _isolation_efficiency(self, det) -> np.ndarray:
        """The model's efficiencies with the detector's named engine at its remaining
        thrust."""
        eff = np.array(self.plant.efficiency, float)
        eff[det.engine - 1] = 0.0 if det.mode in ("loss", "stuck") or \
            not np.isfinite(det.efficiency) else float(det.efficiency)
        return eff

    def _axial_bias_n(self) -> float:
        """The model's axial force bias [N]: what it says acts along the thrust axis
        whatever the throttles (the allocation takes it from the command)."""
        return float(self.plant.bias[0]) * float(self.scales[0])

    def _lit_thrust(self, q_eff, efficiency, lit) -> tuple[float, float, np.ndarray]:
        """Full thrust [N] and effective specific impulse [s] of the lit engines, and each
        engine's full-throttle thrust over its specific impulse [N/s] (the mass flow times g0).

        The full thrust is the model's axial force at full throttle: the engines' columns
        and the axial bias, as the allocation delivers it. Why: fitted in noise, the bias
        absorbs most of the efficiencies' error at the maneuver's throttles (the two are
        strongly anti-correlated there), so the engines' sum alone reads the thrust low;
        guidance's throttle is then the engines' share less than it says, and a turn at its
        ceiling loses that thrust (six engines, one lost, LN-200: an efficiency sum 2 % low
        against a bias 2 % high cost 9 kN and a 45 m/s touchdown). The specific impulse is
        scaled with it, so the mass flow at full throttle is the engines' own."""
        engines = float((q_eff[0] * self.geom.throttle_max)[lit].sum())
        thrust_full = max(engines + self._axial_bias_n(), 0.0) if engines > 0.0 else 0.0
        flow = self.geom.max_thrust_n * efficiency / self.geom.isp_s
        return thrust_full, thrust_full / max(float(flow[lit].sum()), 1e-9), flow

    def _lit_set_values(self, lit):
        """``_lit_thrust`` of the model and the throttle bounds of the lit set, worked out
        again only when the set or the model changes (not every step: small numpy calls
        were a fifth of the step). The model's arrays are replaced, never written in
        place, so holding them and comparing identities is the check; the values are
        read, never written, by the step."""
        q_eff, plant, key = self._q_eff, self.plant, lit.tobytes()
        c = self._lit_set_cache
        if c is not None and c[0] is q_eff and c[1] is plant and c[2] == key:
            return c[3]
        values = (*self._lit_thrust(q_eff, plant.efficiency, lit),
                  np.where(lit, self.geom.throttle_min, 0.0),
                  np.where(lit, self.geom.throttle_max, 0.0))
        self._lit_set_cache = (q_eff, plant, key, values)
        return values

    def _turn_short_for_maneuver(self, det) -> bool:
        """Whether the turn cannot afford the maneuver flown on the model from before the
        failure: the named engine's lost share of the thrust missing for the maneuver's
        length, made up over the time to the gate, needs more than (half) the throttle
        the turn has to spare on the isolation.

        Where it can afford it the maneuver is flown on that model: the failure's
        transient, fought by the attitude loop on the wrong model, excites the engines
        beyond the multisine (with an LN-200 and lagging engines, 0.06 s spread 10 % behind
        10 ms, each engine lost or at 40 % at 6 and 31 s, IMU seeds 1 and 2: the
        estimate's error median 0.087 on that model against 0.110 on the isolation and
        0.158 on it settled 0.3 s; session 10)."""
        eff = self._isolation_efficiency(det)
        q_iso = PlantModel(eff, self.plant.bias).effectiveness(self.geom)
        lit = self.lit_engines()
        thrust_full, isp, _ = self._lit_thrust(q_iso, eff, lit)
        spare = self.guidance.turn_spare_throttle(
            self.nav.state(), self.mass_kg, thrust_full, isp,
            self._balanced_share(lit, q_iso, thrust_full))
        i = det.engine - 1
        if 0.0 < eff[i] < self.adaptation.lockout + LOCKOUT_DOUBT:
            # Named weak near the lockout line: the estimate may shut it, and the turn then
            # flies on the others alone (six engines, one at 30 % at 27.9-40.4 s, read 0.299
            # and shut: flown on the model before the failure, the turn reached the gate at
            # 15-21 m/s; the same engines lost landed).
            out = lit.copy()
            out[i] = False
            full_out, isp_out, _ = self._lit_thrust(q_iso, eff, out)
            spare = min(spare, self.guidance.turn_spare_throttle(
                self.nav.state(), self.mass_kg, full_out, isp_out,
                self._balanced_share(out, q_iso, full_out)))
        lost = (self._q_eff[0, i] - q_iso[0, i]) * float(self._held[i]) / max(thrust_full, 1.0)
        length = self.adaptation.cfg.maneuver_T_s + ISOLATION_SETTLE_S
        return spare < MAKEUP_FACTOR * lost * length / max(self._time_to_gate_s(), length)

    def _fly_maneuver_on_isolation(self, det) -> None:
        """Allocate the maneuver on the detector's isolation: the named engine at its
        remaining thrust, held at its throttle, still lit and excited, so the estimate
        covers it and can correct a wrong isolation. Flown on the model before the
        failure, the turn loses the named engine's share of its thrust for the maneuver's
        length (a six-engine vehicle losing one at 20 s: 5 m/s it could not make up
        before the gate)."""
        i = det.engine - 1
        self.plant = PlantModel(self._isolation_efficiency(det),
                                np.array(self.plant.bias, float))
        self._q_eff = self.plant.effectiveness(self.geom)
        # On the isolation's turn set: two engines lost side by side, four of the six fly
        # the maneuver at 400 kN where all six balance 343 (and the named one, pinned).
        self._choose_turn_set()
        # The named engine is held at its throttle, inside the excitation's room: a model
        # that gives it no thrust would let an allocator put it anywhere (the
        # pseudo-inverse at 0, clipped to its minimum, with the excitation clipped away).
        amp = self.adaptation.cfg.maneuver_amp
        self._pin = (i, min(max(float(self._held[i]), self.geom.throttle_min[i] + amp),
                            self.geom.throttle_max[i] - amp))
        # The turn's throttle steps up for the thrust lost now, before the window, not at
        # the next guidance update inside it: a step in every command mid-window, seen
        # through lagging engines, read a 40 % engine at 5 %.
        self.guidance.replan()

    def _adopt_unshuttable(self, i: int) -> None:
        """Engine ``i`` was shut and still thrusts at full: model it lit at full throttle
        (its nominal efficiency; its wrench is then known, not estimated), put the bias back
        to the model's before it failed (the estimate's bias had absorbed that wrench), and
        let guidance fly what the balanced thrust allows.

        If the smallest thrust that balances it exceeds the weight there is no hover and no
        constant-speed descent: guidance flies a terminal burn to the ground instead of
        the vertical descent (:meth:`gnc.guidance.Guidance.terminal_burn`).
        """
        self.unshuttable[i] = True
        self.locked_out[i] = False
        self.turn_off[:] = False  # the terminal burn's sets from here (_choose_turn_set)
        self._turn_shuts = False
        self.adaptation.stop_listening()
        self.adaptation.known[i] = 1.0  # its wrench is known: see the model below
        eff = np.array(self.plant.efficiency, float)
        eff[i] = 1.0
        self.plant = PlantModel(eff, np.array(self._bias_before_failure, float))
        self._q_eff = self.plant.effectiveness(self.geom)
        # Engines shut before (another failure) fly in no leg: a set with one of them in
        # it was flown with a dead engine (engine 5 lost at 12 s, then engine 2 stuck and
        # unshuttable at 40 s: 27 deg at touchdown).
        out = tuple(int(k) for k in np.flatnonzero(self.locked_out) if k != i)
        leg_lit, leg_min_n = terminal_leg_set(self.geom, i + 1, TERMINAL_RANGE_RATIO, out=out)
        weight = self.mass_kg * self.planet.surface_gravity_mps2
        if not np.isfinite(leg_min_n) or leg_min_n > (1.0 - HOVER_MARGIN) * weight:
            lit = [k for k in range(self.geom.n) if not self.locked_out[k] and k != i]
            now, _ = subset_thrust_range(self.geom, i + 1, lit)
            # Shares of the model's full axial force, bias included, as guidance's throttle.
            b = self._axial_bias_n()
            full, _, _ = self._lit_thrust(self._q_eff, self.plant.efficiency, ~self.locked_out)
            # The last leg flies on the stuck engine and the leg's set against it (see
            # terminal_leg_set: both ways about both axes); until then on every engine lit.
            self.terminal_set = np.zeros(self.geom.n, bool)
            self.terminal_set[[i] + [k - 1 for k in leg_lit]] = True
            self._steering_front = steering_sets(self.geom, i + 1, out=out)
            self.guidance.terminal_burn(
                (now + b) / full + HOVER_MARGIN if np.isfinite(now) else 1.0,
                leg_min_n if np.isfinite(leg_min_n) else full)
        self.detector.rearm(self.plant)

    def _adopt(self, result) -> None:
        """Replace the plant model by the estimate; lock out engines found failed.

        An estimate that finds more than one new failed engine for one detected failure is
        not believed (a fit gone wrong, e.g. in noise): the detector's isolation is flown
        instead, if it named one, else the model stays as it was.
        """
        self._isolated_lockout = None  # an estimate replaces the detector's word
        guess, self._isolated_guess = self._isolated_guess, None
        held = self._implausible(result)
        if held and self._repeat_periods(True) == 0:
            # No time to fly it again: the same window's estimate with those engines held
            # at the end of [0, 1] they are beyond, the rest estimated with them (engine 5
            # read at 1.83, standard error 0.24, beside engine 2 lost at 42.9 s with
            # lagging engines: flown on, the gate at 11.8 m/s and the ground at 4.2).
            again = self.adaptation.refit(held)
            if again is not None:
                result = again
                self.bounded_refits += 1
        plant, failed = adopted_plant(result.theta, result.bias, self.geom, self.scales,
                                      self.adaptation.lockout)
        repeated, self._repeated = self._repeated, None
        unconfirmed = self._unconfirmed(repeated, failed & ~self.locked_out)
        if unconfirmed:
            again = self.adaptation.refit(unconfirmed)
            if again is not None:
                result = again
                self.unconfirmed_lockouts += len(unconfirmed)
                plant, failed = adopted_plant(result.theta, result.bias, self.geom,
                                              self.scales, self.adaptation.lockout)
        # The bias lost an engine's column: the estimate shuts a stuck engine.
        shuts_stuck = bool((failed & ~self.locked_out).any()) and \
            not np.array_equal(np.asarray(plant.bias), np.asarray(result.bias, float))
        if int((failed & ~self.locked_out).sum()) > 1:
            self.rejected_estimates += 1
            self.adaptation.status = "estimate rejected: more than one engine failed at once"
            det = self.detections[-1] if self.detections else None
            if det is not None and det.engine is not None:
                self._adopt_isolation(det)
            else:
                self.detector.rearm(self.plant)
            return
        if guess is not None:
            plant, failed = self._restore_misnamed(guess, result, plant, failed)
        if self.unshuttable.any():  # known, not re-estimated
            eff = np.where(self.unshuttable, 1.0, plant.efficiency)
            plant = PlantModel(eff, plant.bias)
            failed &= ~self.unshuttable
        self.plant = plant
        self.locked_out |= failed
        self._q_eff = self.plant.effectiveness(self.geom)
        self._choose_sets()
        fit = getattr(self.adaptation, "lag_fit", None)
        if fit is not None and fit.status != "not identifiable":
            self._adopt_lag(fit)
        cov = np.zeros((self.geom.n + 3, self.geom.n + 3))
        cov[:self.geom.n, :self.geom.n] = result.cov
        cov[self.geom.n:, self.geom.n:] = np.diag(np.asarray(result.bias_std_err) ** 2)
        self.detector.rearm(self.plant, cov)
        self._deferred_repeat = None
        if shuts_stuck:
            holdoff = getattr(getattr(self.detector, "cfg", None), "holdoff_s", 0.0)
            self._deferred_repeat = (result, self.nav.time_s + holdoff + CONFIRM_SHUT_S)
            return
        self._repeat_if_poor(result)

    def _repeat_when_shut(self, clock_s: float) -> None:
        """Fly the repeat an estimate that shut a stuck engine deferred (CONFIRM_SHUT_S),
        once the wait is over, unless a maneuver is already under way."""
        result, at_s = self._deferred_repeat
        if clock_s < at_s:
            return
        self._deferred_repeat = None
        if not self.adaptation.active:
            self._repeat_if_poor(result)

    def _unconfirmed(self, repeated, new) -> dict[int, float]:
        """Engines a repeat's estimate would newly shut (``new``, (n,) bool) that nothing
        else says failed: not the engine the detection named, and read healthy by the
        estimate the repeat was flown for (``repeated``; its efficiency more than 3
        standard errors above the lockout line), each with that efficiency (at most 1) to
        hold it at in a refit of the window. The detector is suspended while a repeat
        flies, so a failure then would have no alarm; one wrong fit is far likelier: eight
        engines on dispersed lags, engine 7 stuck at 8.8 s, a repeat read its neighbour,
        engine 8 (lit at 0.87 and read 1.17 +- 0.13 before), at 0.07 +- 0.10 with its lag
        at 0 and shut it: two adjacent engines out, the turn crashed at 129 m/s."""
        if repeated is None or not new.any():
            return {}
        det = self.detections[-1] if self.detections else None
        named = det.engine - 1 if det is not None and det.engine is not None else -1
        theta = np.asarray(repeated.theta, float)[:self.geom.n]
        se = np.asarray(repeated.std_err, float)[:self.geom.n]
        lock = self.adaptation.lockout
        return {int(i): float(min(theta[i], 1.0)) for i in np.flatnonzero(new)
                if i != named and se[i] > 0.0 and theta[i] - 3.0 * se[i] > lock}

    def _restore_misnamed(self, guess, result, plant, failed):
        """``(plant, failed)`` with the engine the detector's isolation named given back its
        former efficiency (and lit again if the isolation locked it out) when the estimate
        finds the failure on another engine: one the window measured, with at least
        ``MISNAMED_SHARE`` of the thrust loss the isolation named and beyond 3 standard
        errors, while the named engine was not lit over the window (no data of it; its
        value was the isolation's, carried).

        Why: on slow engines (lags 0.13 s +- 25 % behind 0.03 s) a loss 0.3 s into the
        eight-engine descent, while the engines shut at the gate still decay, was named
        on a neighbour at 40-50 % (engine 1 lost named engine 8, engine 4 named engine 5).
        The estimate found the lost engine at 0, but the neighbour, not lit in the window,
        kept the isolation's value: the descent flew a healthy engine as half of one, and
        touched down at 6.7 deg. One failure named wrong is far likelier than two at
        once; an engine the window measured is estimated as always."""
        j, before, named = guess
        n = self.geom.n
        seen = self.adaptation.lit_over_window
        if seen[j] or before - named <= 0.0:
            return plant, failed
        theta = np.asarray(result.theta, float)[:n]
        se = np.asarray(result.std_err, float)[:n]
        drop = np.asarray(self.plant.efficiency, float) - theta
        found = seen & (drop > MISNAMED_SHARE * (before - named)) & (drop > 3.0 * se)
        found[j] = False
        if not found.any():
            return plant, failed
        eff = np.array(plant.efficiency, float)
        eff[j] = before
        failed = failed.copy()
        failed[j] = False
        self.locked_out[j] = False
        self.restored_engines += 1
        return PlantModel(eff, np.array(plant.bias, float)), failed

    def _adopt_lag(self, fit) -> None:
        """The identified lag goes where it matters next: the attitude loop compensates
        it, and the detector's engine model learns it."""
        self.controller.set_engine_lag(fit.lag_s)
        if hasattr(self.detector, "lag"):
            self.detector.lag = fit.lag_s if fit.lags_s is None else np.array(fit.lags_s)
            self.detector.delay_s = fit.delay_s

    def _listen_for_lag(self) -> None:
        """In the vertical descent with no lag identified (no maneuver flown, or a failure
        flown on the detector's isolation), open a window of the loop's own data to
        identify it from (``adaptation.closed_loop_lag``). Why: four engines of six hover
        near their floor, and on an uncompensated 0.1 s lag the descent limit-cycled
        there, the pairs taking turns at the floor for 20 s (engine 5 stuck at 33.8, 38.2
        and 42.9 s, lag 0.08 s, spread 0.2, dead time 0.02 s); a healthy descent's did
        too, and a failure in it was then named on the wrong engine (engine 6 stuck at
        54.6 s named engine 1). The cycle is itself the excitation that tells the lag; a
        calm descent's window is not fitted."""
        ad = self.adaptation
        if ad.lag_fit is not None or ad.active or ad.listening or self.unshuttable.any() or \
                self._time_to_go_s() < ad.cfg.maneuver_T_s:
            # Nor with a stuck engine that cannot shut: the vehicle flies a terminal
            # burn's schedule (or has no landing), not a descent to read the lag from.
            return
        if self.detections and self.nav.time_s - self.detections[-1].time_s < LISTEN_SETTLE_S:
            return
        ad.listen_for_lag(self.nav.time_s, self._interval + 1, self.plant.efficiency)

    def _repeat_if_poor(self, result) -> None:
        """Fly the maneuver again when the estimate cannot be the plant, or is too poor to
        fly a turn with little to spare on.

        Implausible: an engine's efficiency more than IMPLAUSIBLE_SIGMAS standard errors
        (and IMPLAUSIBLE_MARGIN) below 0 or above 1. Why: with an LN-200 and lagging
        engines an early fit read the lost engine at -0.35 and its neighbours at 1.25 (4
        standard errors out) and the vehicle crashed on it; a second window gave a model it
        landed on. Imprecise: the standard error of an engine's efficiency above
        ``adaptation.repeat_std_err``, of an engine still lit (not one the estimate has
        just locked out). Why: six engines less one fly the turn with about 1 %
        of their thrust to spare, and an LN-200's one-period estimate (standard errors
        0.02-0.09) read the thrust low by more than that in a quarter of the losses.

        The repeat flies the multisine back to back as many periods as fit before the
        gate, up to ``adaptation.repeat_periods`` (its standard errors those of one period
        over the square root of the count; an imprecise estimate is repeated only over
        more periods than it came from); the estimate is flown meanwhile (it holds the
        failure), the new one replaces it."""
        wrong = bool(self._implausible(result))
        se = np.asarray(result.std_err, float)[:self.geom.n]
        limit = self.adaptation.cfg.repeat_std_err
        # Engines now locked out are shut: how well they were read no longer matters.
        imprecise = limit > 0.0 and bool((se > limit)[~self.locked_out].any())
        if not (wrong or imprecise):
            return
        periods = self._repeat_periods(wrong)
        if periods == 0:
            return
        self.repeated_maneuvers += 1
        self.detector.suspended = True
        self._repeated = result
        self.adaptation.start(self.nav.time_s, self._interval + 1, self.plant.efficiency,
                              periods=periods)

    def _implausible(self, result) -> dict[int, float]:
        """Engines whose estimated efficiency cannot be the plant's (IMPLAUSIBLE_SIGMAS
        standard errors, and IMPLAUSIBLE_MARGIN, outside [0, 1]), each with the end of
        [0, 1] it is beyond (index -> 0 or 1). Engines not estimated (fixed: no standard
        error) aside."""
        theta = np.asarray(result.theta, float)[:self.geom.n]
        se = np.asarray(result.std_err, float)[:self.geom.n]
        out = np.maximum(IMPLAUSIBLE_SIGMAS * se, IMPLAUSIBLE_MARGIN)
        bad = (se > 0.0) & ((theta < -out) | (theta > 1.0 + out))
        return {int(i): (0.0 if theta[i] < 0.0 else 1.0) for i in np.flatnonzero(bad)}

    def _repeat_periods(self, wrong: bool) -> int:
        """Periods a repeated maneuver can fly before the gate (0: none can): as many as
        fit, up to ``adaptation.repeat_periods``; an imprecise (not ``wrong``) estimate
        only over more periods than it came from; none in the vertical descent or after
        MAX_REPEATS repeats."""
        if self.repeated_maneuvers >= MAX_REPEATS or self._phase != Phase.GRAVITY_TURN:
            return 0
        cfg = self.adaptation.cfg
        periods = min(cfg.repeat_periods, math.floor(
            (self._time_to_gate_s() - MANEUVER_MARGIN_S) / cfg.maneuver_T_s))
        return periods if periods >= (1 if wrong else self.adaptation.periods + 1) else 0

    def _choose_leg_set(self, nav) -> None:
        """The engines a terminal burn's last leg flies on, chosen where it begins: the
        thrust that takes the descent speed at the ground from here at a constant
        deceleration, upright, and of the sets that can steer around the stuck engine
        (:func:`gnc.feasibility.steering_sets`) the one whose range holds it best
        (:func:`gnc.feasibility.leg_set_for`). A failure found near the gate leaves the
        vehicle slower than the burn was planned for, and the set planned (the most
        engines for its least thrust) then stops it above the ground; one found high up
        needs the planned set's top. Within the leg (called each step), the set changes for
        one that reaches lower when the leg needs ``LEG_RESET_SHORT`` less than its set's
        least, ``LEG_RESET_MIN_S`` or more from the ground (``leg_set_changes``)."""
        if not self._steering_front:
            return
        v_down, h = self._descent_rate_mps(nav), self.planet.altitude(nav.r_m)
        decel = self.guidance.leg_deceleration_mps2(v_down, h)
        need = self.mass_kg * (self.planet.surface_gravity_mps2 + decel)
        if self._leg_row is not None:
            # Flying the leg: change sets only when the thrust it needs has fallen below
            # the set's least (it would brake harder than the law asks, to the ground
            # below the envelope's speed, the moment it cannot balance tilting the
            # vehicle), with time left to settle on another.
            t_go = 2.0 * max(h, 0.0) / max(v_down + self.guidance.cfg.descent_speed_mps, 0.1)
            if need >= (1.0 - LEG_RESET_SHORT) * self._leg_row[1] or t_go < LEG_RESET_MIN_S:
                return
        row = leg_set_for(self._steering_front, need)
        if self._leg_row is not None and row[1] >= self._leg_row[1]:
            return  # no set reaches lower
        if self._leg_row is not None:
            self.leg_set_changes += 1
        self._leg_row = row
        stuck = np.flatnonzero(self.unshuttable)
        self.terminal_set = np.zeros(self.geom.n, bool)
        self.terminal_set[list(stuck) + [k - 1 for k in row[0]]] = True

    def _gate_choice(self) -> np.ndarray | None:
        """The engines :func:`gate_vertical_set` would shut at the mass now, or None to
        keep the descent's set (``guidance.vd_set_at_gate`` off, an estimate not yet made,
        an engine that cannot shut: its terminal burn flies its own sets)."""
        if not self.guidance.cfg.vd_set_at_gate or self.unshuttable.any() or \
                self.plant is self._nominal_plant:
            return None
        lit = tuple(int(i) for i in np.flatnonzero(~self.locked_out & ~self.vd_off))
        if len(lit) < VD_SET_MIN_SIZE:
            return None
        return gate_vertical_set(self.plant, self.geom, self.scales, self.mass_kg,
                                 self.locked_out, lit, self.planet.surface_gravity_mps2,
                                 VD_SET_MIN_SIZE)

    def _descent_set_at_gate(self) -> np.ndarray:
        """The engines the vertical descent would fly if it began now: its set, or the
        one the gate would choose (:meth:`_gate_choice`, looked at twice a second while a
        planned braking flies). Guidance's stall rule asks whether they can sink from a
        hover: judged on a set the gate would not fly, six engines less two began the
        descent 27 m up with 45 m/s across."""
        if self.nav.time_s >= self._descent_look_next_s:
            self._descent_look_next_s = self.nav.time_s + 0.5
            off = self._gate_choice()
            self._descent_look = None if off is None else ~off
        if self._descent_look is None:
            return ~self.locked_out & ~self.vd_off
        return self._descent_look

    def _choose_vertical_set_at_gate(self) -> None:
        """Entering the vertical descent: a lit set chosen at a failure for a guess of the
        gate mass that cannot hover at the mass now is chosen again at it, smaller sets
        too (:meth:`_gate_choice`); a set that hovers stays as it is."""
        off = self._gate_choice()
        if off is not None:
            self.vd_off = off
            self.gate_set_changes += 1

    def _choose_vertical_set(self) -> None:
        self.vd_off = vertical_engine_off(self.plant, self.geom, self.scales, self.mass_kg,
                                          self.locked_out, self.vd_off,
                                          self.planet.surface_gravity_mps2)

    def _choose_sets(self) -> None:
        """The descent's and the turn's engines, again from a new model."""
        self._choose_vertical_set()
        self._choose_turn_set()

    def _choose_turn_set(self) -> None:
        """The engines the gravity turn shuts for thrust (``guidance.gt_turn_set``, see
        ``TURN_SET_GAIN``): none unless fewer of the healthy ones steer more. Only engines
        the model gives thrust are weighed (an isolation's named engine, pinned through its
        maneuver, stays as it is). An engine that cannot shut flies its own sets (the
        terminal burn's), and the turn shuts none then."""
        n = self.geom.n
        step = TURN_SET_EFF_STEP
        eff = np.round(np.where(self.locked_out, 0.0, self.plant.efficiency) / step) * step
        healthy = np.flatnonzero(eff > 0.0)
        self.turn_off = np.zeros(n, bool)
        self._turn_shuts = False
        if not self.guidance.cfg.gt_turn_set or self.unshuttable.any() or len(healthy) < 4:
            return
        q = PlantModel(eff, np.zeros(3)).effectiveness(self.geom)
        chosen = most_thrust_set(q, healthy, self.geom.throttle_min, self.geom.throttle_max,
                                 steering_margin_nm(self.geom), TURN_SET_GAIN,
                                 TURN_SET_MAX_OFF)
        self.turn_off[healthy] = True
        self.turn_off[list(chosen)] = False
        self._turn_shuts = bool(self.turn_off.any())

    # -- flight-software rate -------------------------------------------------------------
    def lit_engines(self) -> np.ndarray:
        """Engines the flight software keeps lit in the current phase.

        In vertical descent the vertical-descent set is lit, in the gravity turn the
        turn's (both chosen again from the estimate whenever the model changes).
        """
        lit = ~self.locked_out
        if self._phase == Phase.VERTICAL_DESCENT:
            lit &= ~self.vd_off
        elif self._turn_shuts and self._phase == Phase.GRAVITY_TURN:
            lit &= ~self.turn_off  # (a microsecond a step: only when it shuts one)
        if getattr(self.guidance, "in_terminal_leg", False):
            lit &= self.terminal_set
        return lit

    def step(self, clock_s: float | None = None) -> FswOutput:
        """Run detection, guidance, control and allocation once on the latest navigated
        state. ``clock_s`` is the flight computer's clock (default: the navigation time)."""
        clock = self.nav.time_s if clock_s is None else clock_s
        if not self._checkout_flown:
            self._checkout(clock)
        self._detect(clock)
        if self._deferred_repeat is not None:
            self._repeat_when_shut(clock)
        if self._phase == Phase.VERTICAL_DESCENT and self.adaptation.estimate_lag:
            self._listen_for_lag()
        nav = self.nav.state()
        lit = self.lit_engines()
        q_eff = self._q_eff
        set_values = self._lit_set_values(lit)
        thrust_full, isp, flow, _, _ = set_values
        lit_first = lit
        self._update_balanced_share(lit, q_eff, thrust_full)
        if self._trimming_thrust():
            # The set's cached values stand for the model and the lit set (replaced, never
            # written, when either changes).
            self.guidance.thrust_scale = self.thrust_trim.update(self._lit_set_cache)
        cmd = self.guidance.command(nav, self.mass_kg, thrust_full, isp)
        if clock < self._hold_braking_until_s and not self.unshuttable.any() and \
                cmd.phase == Phase.GRAVITY_TURN:
            # Until the shut-down is seen to take, brake no harder than the turn's least
            # throttle: an engine that cannot shut leaves a terminal burn that needs the
            # speed (near the gate the turn brakes at some 9 m/s^2, and 0.2 s of it was
            # the landing at 50.4-50.5 s); one that shut costs the turn 0.35 s of braking,
            # which eight engines make up so near the gate (CONFIRM_HOLD_WITHIN_S).
            least = self.guidance.cfg.gt_throttle_min
            if cmd.throttle > least:
                cmd = GuidanceCommand(cmd.phase, cmd.direction, least * thrust_full, least)
        leg = getattr(self.guidance, "in_terminal_leg", False)
        if cmd.phase != self._phase or leg != self._terminal_leg:
            self._phase = cmd.phase
            if leg and not self._terminal_leg:
                self._choose_leg_set(nav)
            self._terminal_leg = leg
            # A terminal burn's last leg is flown like the vertical descent: thrust is the
            # descent-rate control, on a smaller set of engines.
            if cmd.phase == Phase.VERTICAL_DESCENT and not leg:
                self._choose_vertical_set_at_gate()
            if cmd.phase == Phase.VERTICAL_DESCENT or leg:
                self.controller.use_vertical_descent_gains()
                weights = self.leg_weights if leg else self.vd_weights
                if weights is not None:
                    self.allocator.weights = weights.copy()
            if self.reset_integrator_at_gate:
                self.controller.reset_integrator()
            self.detector.hold_off()  # engines shut, the others step up: a transient
            if self.adaptation.active:
                # The lit set changes under the maneuver: its window would mix two plants.
                # Fly it again from here, on the new set.
                self.adaptation.restart(self.nav.time_s, self._interval + 1,
                                        self.plant.efficiency)
            lit = self.lit_engines()
        elif leg:
            self._choose_leg_set(nav)  # a set that reaches lower, if the leg needs one
            lit = self.lit_engines()
        direction = cmd.direction
        if self.pointing_offset is not None:
            rot = nav.dcm @ np.asarray(self.pointing_offset(nav.time_s), float)
            direction = np.array(dcm(from_rotvec(tuple(rot)))) @ direction
        moment = self.controller.moment_command(direction, nav.dcm, nav.omega_radps,
                                                self.mass_kg)
        if lit is not lit_first:  # a phase or the leg's set changed the lit set
            set_values = self._lit_set_values(lit)
        _, _, _, lower, upper = set_values
        active = self.adaptation.active
        excite = np.where(lit, self.adaptation.excitation(self.nav.time_s), 0.0) if active \
            else None
        room = self.adaptation.cfg.maneuver_amp if active else 0.0
        m_pitch, m_yaw = moment[1:].tolist()
        command = np.array([cmd.thrust_n, m_pitch, m_yaw])
        bias = self._bias_of_model()
        ramp = None
        if self.slew_per_step > 0.0 and self._started:
            lower, upper, ramp = self._slew_bounds(lit, lower, upper)
            bias = bias + q_eff @ ramp
        # Bytes, not .any(): numpy's reductions cost a microsecond each on 8 engines.
        any_stuck = self.unshuttable.tobytes() != self._none_stuck and \
            np.count_nonzero(self.unshuttable & lit) > 0
        stuck = self.unshuttable & lit if any_stuck else self._no_pin
        if self._pin is not None and not active:
            self._pin = None  # the maneuver is over: every engine allocated again
        pinned = self._no_pin
        if self._pin is not None:
            pinned = np.zeros(self.geom.n, bool)
            pinned[self._pin[0]] = lit[self._pin[0]]
        any_pinned = bool(pinned[self._pin[0]]) if self._pin is not None else False
        engine_lower, engine_upper = lower, upper
        if any_stuck or any_pinned:
            # Lit at full whatever the command (stuck) or held where it was (pinned): a
            # known wrench the others allocate around.
            fixed = np.where(stuck, self.geom.throttle_max, 0.0)
            fixed = np.where(pinned & ~stuck, self._pin[1] if any_pinned else 0.0, fixed)
            held = stuck | pinned
            bias = bias + q_eff[:, held] @ fixed[held]
            lower = np.where(held, 0.0, lower)
            upper = np.where(held, 0.0, upper)
        if self.braking_weights is not None and cmd.phase == Phase.GRAVITY_TURN and not leg:
            # A planned braking flies the thrust it plans on: with the turn's attitude-first
            # weights the turn upright at a hover's end came with thrust it had not asked
            # for (allocation.braking_weights).
            want = self.braking_weights if self.guidance.braking else self._turn_weights
            if self.allocator.weights is not want:
                self.allocator.weights = want
        res = self.allocator.solve(q_eff, command, lower, upper, bias=bias, room=room)
        self.controller.saturated = _saturation(res.unmet_axes)
        self.guidance.allocation_unmet = bool(res.unmet_axes)
        burn = None  # (flown * flow).sum(), when the compiled tail worked it out
        if self._tail is not None and excite is None and not any_pinned and not any_stuck \
                and ramp is None:
            # The common path's last lines in one compiled call, to the bit
            # (gnc.step_kernels).
            throttle, flown, burn = self._tail(lit, res.throttle, lower, upper, flow)
        else:
            throttle, flown = self._throttles_flown(lit, res, excite, pinned, any_pinned,
                                                    stuck, any_stuck, ramp, lower, upper,
                                                    engine_lower, engine_upper)
        self._started = True
        self._held = flown
        # A planned braking turns the vehicle: the moment that takes is not the model's
        # error, which is what the held moment stands for.
        turn = cmd.phase == Phase.GRAVITY_TURN and not leg and not res.unmet_axes and \
            not self.guidance.braking
        self.held_moment.update(self._lit_set_cache, m_pitch, m_yaw, self.dt, turn)
        if self.plant is not self._nominal_plant and self._trimming_thrust():
            self.thrust_trim.flown((float(q_eff[0] @ flown) + self._axial_bias_n())
                                   / self.mass_kg if turn and not active else None)
        if burn is None:
            burn = float((flown * flow).sum())
        self.mass_kg -= burn / self.planet.g0_mps2 * self.dt
        return FswOutput(throttle, lit, cmd, moment, res, nav, self.mass_kg)

    def _throttles_flown(self, lit, res, excite, pinned, any_pinned, stuck, any_stuck, ramp,
                         lower, upper, engine_lower, engine_upper):
        """The throttles sent and the throttles flown (clipped to the engines' range, stuck
        and pinned engines where they are held, a shut engine's slew ramp added)."""
        throttle = np.where(lit, res.throttle if excite is None else res.throttle + excite,
                            0.0)
        if any_pinned:
            throttle = np.where(pinned, self._pin[1] + (0.0 if excite is None else excite),
                                throttle)
            lower, upper = np.where(pinned, engine_lower, lower), \
                np.where(pinned, engine_upper, upper)
        # The engines clip what leaves their range; the mass estimate follows suit
        # (numpy.clip's own definition, without its wrapper's cost).
        flown = np.minimum(np.maximum(throttle, lower), upper)
        if any_stuck:
            throttle = np.where(stuck, self.geom.throttle_max, throttle)
            flown = np.where(stuck, self.geom.throttle_max, flown)
        if ramp is not None:
            flown = flown + ramp
        return throttle, flown

    def _trimming_thrust(self) -> bool:
        """Whether the thrust trim (gnc.thrust_trim) is on and the model an estimate: the
        design model is the engines' own until a failure, and a healthy flight flies as it
        always did (no trim work at the IMU rate either)."""
        return self.thrust_trim.tau > 0.0 and self.plant is not self._nominal_plant

    def _bias_of_model(self) -> np.ndarray:
        """The model's biases in N and N m (worked out again only when the model is
        replaced: its arrays are never written in place)."""
        if self._bias_key is not self.plant:
            self._bias_key = self.plant
            self._bias_n = _read_only(self.plant.bias_vector(self.scales))
        return self._bias_n

    def _update_balanced_share(self, lit, q_eff, thrust_full: float) -> None:
        """Tell guidance the share of the lit engines' full thrust they give with zero
        pitch and yaw moment (a linear program, solved again only when the lit set or the
        model changes): an unbalanced set cannot be flown at its sum; and, while a planned
        braking flies, the least thrust of the vertical descent's set."""
        # The model's arrays are replaced, never written in place (see _lit_set_values):
        # its identity stands for its values and bias.
        sets = lit.tobytes() + self.unshuttable.tobytes()
        k = self._balanced_key
        if k is None or k[0] is not q_eff or k[1] is not self.plant or k[2] != sets:
            self._balanced_key = (q_eff, self.plant, sets)
            self.guidance.balanced_share = self._balanced_share(lit, q_eff, thrust_full)
            self.guidance.balanced_floor_n = self._balanced_floor(lit, q_eff)
            self.guidance.turn_accel_radps2 = self._turn_accel(lit, q_eff)
            self._ceiling_trim_next_s = -math.inf
        if self.guidance.braking:
            # The vertical descent's set's floor, for guidance's stall rule (which reads
            # it only while a planned braking flies).
            descent = self._descent_set_at_gate()
            k = self._descent_key
            if k is None or k[0] is not q_eff or k[1] != descent.tobytes() + sets:
                self._descent_key = (q_eff, descent.tobytes() + sets)
                self.guidance.descent_floor_n = self._balanced_floor(descent, q_eff)
        if self.held_moment.ready_for(self._lit_set_cache) and not self._terminal_leg and \
                self.nav.time_s >= self._ceiling_trim_next_s and \
                self.guidance.near_ceiling(CEILING_TRIM_NEAR):
            # Near the ceiling: the balance the real engines need is the one the attitude
            # loop holds (gnc.held_moment), not the model's zero.
            self._ceiling_trim_next_s = self.nav.time_s + 1.0 / self.guidance.cfg.update_hz
            held = np.array([self.held_moment.pitch_nm, self.held_moment.yaw_nm])
            share = self._balanced_share(lit, q_eff, thrust_full,
                                         moment_nm=held - self._bias_of_model()[1:])
            if share is not None:
                self.guidance.balanced_share = share
                self.ceiling_trims += 1

    def _balanced_share(self, lit, q_eff, thrust_full: float, moment_nm=None):
        """The largest share of ``thrust_full`` (the model's axial force at full throttle,
        bias included: :meth:`_lit_thrust`) the lit engines give with zero pitch and yaw
        moment (1 where no set balances: the allocation then says so).

        ``moment_nm`` (2,): the engines' pitch and yaw moment to balance to instead of
        zero [N m]; None is returned where none of their throttles give it."""
        lower = np.where(self.unshuttable, self.geom.throttle_max, self.geom.throttle_min)
        _, hi = balanced_range(q_eff, np.flatnonzero(lit), lower, self.geom.throttle_max,
                               moment_nm, lowest=moment_nm is None)
        if not (np.isfinite(hi) and thrust_full > 0):
            return None if moment_nm is not None else 1.0
        share = (hi + self._axial_bias_n()) / thrust_full
        return float(min(max(share, 0.0), 1.0))

    def _turn_accel(self, lit, q_eff) -> float:
        """The angular acceleration [rad/s^2] the lit engines give about their weakest axis
        across the thrust (:func:`gnc.feasibility.least_turn_moment`, a stuck engine held
        at full) at the current mass's pitch inertia."""
        lower = np.where(self.unshuttable, self.geom.throttle_max, self.geom.throttle_min)
        moment = least_turn_moment(q_eff, lit, lower, self.geom.throttle_max)
        return moment / (float(self.controller.inertia_per_kg[1]) * self.mass_kg)

    def _balanced_floor(self, lit, q_eff) -> float:
        """The least axial force [N] the lit engines give with zero pitch and yaw moment,
        bias included (0 where no set balances): the vertical descent's floor. The linear
        program is :meth:`_balanced_share`'s, solved once per problem
        (:func:`gnc.feasibility.balanced_range` keeps it)."""
        lower = np.where(self.unshuttable, self.geom.throttle_max, self.geom.throttle_min)
        lo, _ = balanced_range(q_eff, np.flatnonzero(lit), lower, self.geom.throttle_max)
        return float(lo + self._axial_bias_n()) if np.isfinite(lo) else 0.0

    def _slew_bounds(self, lit, lower, upper):
        """Throttle range this step under the known slew limit, and the throttles of the
        engines ramping down after being shut (0 for the others)."""
        prev = self._held
        step = self.slew_per_step
        ramp = np.where(lit, 0.0, np.maximum(prev - step, 0.0))
        # An engine lit from below its range (relit) slews up from where it is.
        lo = np.where(lit, np.minimum(np.maximum(lower, prev - step), prev + step), 0.0)
        hi = np.where(lit, np.maximum(np.minimum(upper, prev + step), lo), 0.0)
        return lo, hi, ramp


def build_flight_software(vehicle: VehicleConfig, guidance: GuidanceConfig,
                          control: ControlConfig, allocation: AllocationConfig,
                          adaptation: AdaptationConfig, planet: PlanetModel, r_m, v_mps, q,
                          omega_radps, plane_normal_planet, imu_dt_s: float = 0.01,
                          maneuver=None, detector: Detector | None = None,
                          navigator=None, compiled: bool = False) -> FlightSoftware:
    """The default flight software from its config sections (the factory).

    Parameters
    ----------
    vehicle, guidance, control, allocation, adaptation
        The flight software's config sections.
    planet : PlanetModel
        Its planet and site knowledge (gravity, standard gravity).
    r_m, v_mps, q, omega_radps
        Known initial state (inertial CoM position [m] and velocity [m/s], attitude
        quaternion, body rates [rad/s]).
    plane_normal_planet : (3,)
        Normal of the target trajectory plane, planet-fixed at t = 0.
    imu_dt_s : float
        IMU sample interval [s].
    maneuver : Maneuver, optional
        The multisine the lander carries (designed before the flight by the harness with
        ``design/``); required when adaptation is enabled.
    detector : Detector, optional
        Failure detector; default an :class:`OracleDetector` that announces nothing.
    navigator : optional
        The navigator (``update``, ``state``, ``time_s``; ``on_radar`` and ``corrected``
        if it is aided, as :class:`gnc.eskf.ErrorStateKalmanFilter`); default the
        strapdown navigator started from the given state.
    compiled : bool
        Fly the compiled (numba) twins of the flight software's hot paths (the guidance
        predictor, the attitude controller, the allocation front end, the default
        strapdown navigator; a detector or navigator passed in comes built).
    """
    geom = engine_geometry(vehicle)
    scales = reference_scales(vehicle)
    dt = 1.0 / control.fsw_hz
    parts = FswParts(
        navigator=navigator if navigator is not None else StrapdownNavigator(
            planet, vehicle.imu_position_m, r_m, v_mps, q, omega_radps, compiled=compiled),
        guidance=Guidance(guidance, planet, plane_normal_planet, compiled=compiled),
        controller=AttitudeController(control, vehicle.inertia_full_kgm2, vehicle.mass_kg,
                                      compiled=compiled),
        allocator=Allocator(backend=allocation.backend, scales=scales,
                            weights=np.asarray(allocation.weights),
                            regularization=allocation.regularization, dt_s=dt,
                            compiled=compiled),
        adaptation=Adaptation(adaptation, PlantModel.nominal(geom.n).effectiveness(geom),
                              scales, vehicle.imu_position_m, vehicle.inertia_full_kgm2,
                              vehicle.mass_kg, imu_dt_s, allocation.lockout_efficiency,
                              maneuver),
        detector=detector if detector is not None else OracleDetector(()),
        aligner=ImuAligner(imu_dt_s, compiled=compiled),
    )
    if isinstance(adaptation.engine_model_lag_s, float):
        # A known lag (the datasheet's) is compensated from the start.
        parts.controller.set_engine_lag(adaptation.engine_model_lag_s)
    return FlightSoftware(vehicle, parts, planet, dt, control.reset_integrator_at_gate,
                          allocation.vd_weights, allocation.rate_limit_per_s,
                          allocation.leg_weights, compiled=compiled,
                          braking_weights=allocation.braking_weights)


# Mass at the gate as a fraction of the mass when a failure is handled mid-flight: a sizing
# guess for the hover check below (the nominal flight reaches the gate at ~0.85 of its
# mass at 20 s).
GATE_MASS_FRACTION = 0.85
# The fewest engines a descent set chosen again at the gate may keep (three steer both
# ways about both axes when they are not on a line).
VD_SET_MIN_SIZE = 3


# Hover margin to either throttle limit, and the share of its healthy pitch/yaw authority
# the current vertical-descent set may lose before another set is looked for.
HOVER_MARGIN = 0.05
AUTHORITY_KEEP = 0.5
# A terminal burn's last leg flies on the set whose balanced thrust can rise to this multiple
# of its minimum (room to decelerate above it, and to steer).
TERMINAL_RANGE_RATIO = 1.5


@dataclass(frozen=True)
class VerticalSetScore:
    """How well a set of lit engines can fly the vertical descent.

    Attributes
    ----------
    hovers : bool
        The zero-moment hover command (the weight less the modelled biases) can be met
        inside the throttle range with ``HOVER_MARGIN`` to either limit (the least-norm
        throttles, else the bounded least-squares ones).
    authority : float
        The smallest pitch or yaw moment (either sign, scaled units ``M / (T_max D)``) that
        can be added to that hover without a throttle leaving its range: what the set
        keeps for control. 0 if it does not hover.
    violation : float
        How far the least-norm hover throttles leave the range (0 if they hover).
    """

    hovers: bool
    authority: float
    violation: float

    def key(self) -> tuple:
        return (self.hovers, self.authority if self.hovers else -self.violation)


def vertical_set_score(q_scaled: np.ndarray, combo, target: np.ndarray, lo: np.ndarray,
                       hi: np.ndarray) -> VerticalSetScore:
    """Score the engines ``combo`` (indices) for hover command ``target`` (scaled [Fx,
    My, Mz]) on scaled effectiveness ``q_scaled`` (3, n) with throttle limits ``lo``,
    ``hi`` (n,)."""
    idx = list(combo)
    qs = q_scaled[:, idx]
    pinv = np.linalg.pinv(qs)
    t0 = pinv @ target
    lo_c, hi_c = lo[idx] + HOVER_MARGIN, hi[idx] - HOVER_MARGIN
    violation = float(max(np.max(lo_c - t0), np.max(t0 - hi_c), 0.0))
    if violation > 0.0:
        # The least-norm hover leaves the range; another hover may not (with more engines
        # than axes there is a family of them): the bounded least-squares one.
        from scipy.optimize import lsq_linear

        sol = lsq_linear(qs, target, bounds=(lo_c, hi_c), method="bvls")
        if float(np.linalg.norm(qs @ sol.x - target)) > 1e-6 * max(1.0, abs(target[0])):
            return VerticalSetScore(False, 0.0, violation)
        t0 = sol.x
    room = []
    for axis in (1, 2):
        for sign in (1.0, -1.0):
            d = pinv[:, axis] * sign  # throttle change per unit moment
            with np.errstate(divide="ignore", invalid="ignore"):
                up = np.where(d > 1e-12, (hi[idx] - t0) / d, np.inf)
                down = np.where(d < -1e-12, (lo[idx] - t0) / d, np.inf)
            room.append(float(min(up.min(), down.min())))
    return VerticalSetScore(True, min(room), 0.0)


def vertical_engine_off(plant: PlantModel, geom, scales, mass_kg: float, locked_out,
                        planned_off, gravity_mps2: float) -> np.ndarray:
    """Engines to shut in vertical descent (bool mask), chosen from the plant model.

    Policy (run whenever the model changes, so a weak engine that is not locked out is
    judged too). A set of the planned size is scored by :func:`vertical_set_score` at
    ``GATE_MASS_FRACTION`` of ``mass_kg`` (about the gate mass when called at a failure)
    and site gravity ``gravity_mps2`` [m/s^2], with the estimated efficiencies and biases:
    does its hover sit inside the throttle range with margin, and how much pitch and yaw
    moment does it keep on top of the hover.

    - The current set (``planned_off``) is kept if all its engines are healthy (not locked
      out), it hovers, and it keeps at least ``AUTHORITY_KEEP`` of the authority it has
      with every engine at full efficiency. So the paper's set stays for any failure
      outside it, and a weak engine inside it stays lit while it costs less than that.
    - Otherwise the healthy set that hovers with the most authority is chosen (a weak
      engine included, if that is best); if none hovers, the one that misses least.
    """
    n = geom.n
    planned_off = np.asarray(planned_off, bool)
    keep = n - int(planned_off.sum())
    healthy = [i for i in range(n) if not locked_out[i]]
    planned = tuple(i for i in range(n) if not planned_off[i])
    if len(healthy) < 3:
        return planned_off.copy()  # (fewer than 3 healthy: nothing better to choose)
    q = plant.effectiveness(geom) / scales[:, None]
    q_healthy = PlantModel.nominal(n).effectiveness(geom) / scales[:, None]
    target = np.array([mass_kg * GATE_MASS_FRACTION * gravity_mps2 / scales[0], 0.0, 0.0])
    target = target - np.asarray(plant.bias, float)
    lo, hi = geom.throttle_min, geom.throttle_max
    if all(i in healthy for i in planned):
        now = vertical_set_score(q, planned, target, lo, hi)
        full = vertical_set_score(q_healthy, planned, target + np.asarray(plant.bias, float),
                                  lo, hi)
        if now.hovers and now.authority >= AUTHORITY_KEEP * full.authority:
            return planned_off.copy()
    best = None
    for combo in itertools.combinations(healthy, min(keep, len(healthy))):
        score = vertical_set_score(q, combo, target, lo, hi).key()
        if best is None or score > best[0]:
            best = (score, combo)
    off = np.ones(n, bool)
    off[list(best[1])] = False
    return off


def gate_vertical_set(plant: PlantModel, geom, scales, mass_kg: float, locked_out, lit,
                      gravity_mps2: float, min_size: int = 3) -> np.ndarray | None:
    """The vertical descent's set chosen again at the gate (``guidance.vd_set_at_gate``):
    the engines to shut (bool mask), or None to keep ``lit`` (indices).

    Policy. The set chosen at a failure was scored for a guess of the gate mass. If at the
    mass now (``mass_kg``, site gravity ``gravity_mps2`` [m/s^2]) ``lit`` cannot hover the
    weight with zero moment inside the throttle range with ``HOVER_MARGIN``
    (:func:`vertical_set_score`, the model's efficiencies, its biases left out: the
    question is the thrust's reach, not a moment estimate), the healthy sets of its size
    are scored, then one engine fewer at a time down to ``min_size`` (fewer engines reach
    lower: a set whose least balanced thrust is at the weight climbs); the first size
    with a set that hovers both with and without the model's biases gives the one of
    most authority with them. None when ``lit`` hovers or no set does."""
    n = geom.n
    lo, hi = geom.throttle_min, geom.throttle_max
    q = plant.effectiveness(geom) / scales[:, None]
    weight = np.array([mass_kg * gravity_mps2 / scales[0], 0.0, 0.0])
    with_bias = weight - np.asarray(plant.bias, float)
    if vertical_set_score(q, tuple(lit), weight, lo, hi).hovers:
        return None
    healthy = [i for i in range(n) if not locked_out[i]]
    for k in range(min(len(lit), len(healthy)), min_size - 1, -1):
        best = None
        for combo in itertools.combinations(healthy, k):
            if not vertical_set_score(q, combo, weight, lo, hi).hovers:
                continue
            score = vertical_set_score(q, combo, with_bias, lo, hi)
            if score.hovers and (best is None or score.key() > best[0]):
                best = (score.key(), combo)
        if best is not None:
            off = np.ones(n, bool)
            off[list(best[1])] = False
            return off
    return None


def adopted_plant(theta, bias, geom, scales, lockout_efficiency: float):
    """The plant model the flight software flies after an estimate, and the engines it shuts.

    An engine whose efficiency is below the lockout threshold is shut (efficiency 0). If
    the bias carries that engine's own column (it kept thrusting whatever the command:
    stuck), that part of the bias leaves with it, since closing the engine removes the
    thrust.

    Returns
    -------
    (PlantModel, (n,) bool mask of engines locked out)
    """
    eff = np.clip(np.asarray(theta, float), 0.0, 1.5)
    bias = np.asarray(bias, float).copy()
    col = PlantModel.nominal(geom.n).effectiveness(geom) / np.asarray(scales)[:, None]
    failed = eff < lockout_efficiency
    for i in np.nonzero(failed)[0]:
        c = float(col[:, i] @ bias) / float(col[:, i] @ col[:, i])
        if c > 0.5:
            bias -= min(c, 1.0) * col[:, i]
        eff[i] = 0.0
    return PlantModel(eff, bias), failed
