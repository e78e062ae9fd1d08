"""Guidance: a predictive gravity turn to the vertical-descent gate, then vertical descent.

Gravity turn (paper Sec. II): thrust anti-parallel to the planet-relative velocity, kept in
the initial plane by a small cross-range tilt. Its magnitude is the constant throttle that,
flown to the end, reaches the gate speed exactly at the gate altitude; it is found by
shooting on a point-mass gravity-turn model (vectorised over candidate throttles) a few
times a second and clamped to the 20-80 % band that leaves room for attitude control. A
turn short of thrust spends control room (``gt_throttle_short_max``) and, short even so,
flies the braking planned to the gate velocity as a second-order cone program
(``gt_short_plan``, :mod:`gnc.braking_plan`), planned again at each update.

Vertical descent: a velocity loop on [0, 0, -descent speed] (local up), the thrust axis
tilted at most ``vd_tilt_max_deg`` off vertical to remove horizontal speed.
"""

from __future__ import annotations

import enum
import math
from typing import NamedTuple

import numpy as np

from gnc import braking_plan
from gnc.config import GuidanceConfig
from gnc.fastmath import dot, norm
from gnc.navigation import NavState
from gnc.planet import PlanetModel

# Gravity turn -> vertical descent also when the vehicle stops descending (sinks slower
# than this [m/s]) below this many gate altitudes.
STALL_GATE_FACTOR = 4.0
STALL_DESCENT_MPS = 0.1
# Not while a planned braking still has more than this to take out across [m/s]: a plan
# that must stop the fall first hovers above the gate plane to brake what is left across
# (433 kN pairs lost at 38 s: stopped 10 m above the gate at 45-67 m/s across, where the
# vertical descent began and met the ground at that speed).
STALL_ACROSS_MPS = 2.0
# ... and only if the vertical descent's engines can sink from a hover: their least
# balanced thrust below this share of the weight. Four of six engines left at their
# least give 0.96 of it: stopped to brake across, the vehicle climbed 2 m/s into the
# descent, which took 35 s to turn it round, and the propellant ran out 200 m up (the
# same flight begun on the stall landed).
STALL_FLOOR_SHARE = 0.9
# A terminal burn's last leg decelerates at this multiple of the least the balanced thrust
# gives (plus 0.2 m/s^2), so that a thrust a little above the minimum still lands.
TERMINAL_DECEL_MARGIN = 1.25
GATE_MASS_GUESS = 0.95  # share of the current mass left at a terminal burn's gate
LEVEL_HEIGHT_M, LEVEL_TILT_DEG = 5.0, 1.0  # the descent levels out over the last metres
# A terminal leg may tilt this far to take out horizontal speed: 30, not 20, since six
# engines with a stuck one that cannot shut 4 s before the gate (81 m, 17 m/s across) on
# dispersed lags reached the ground at 1.7-2.7 m/s across at 20 (the envelope: 1.4).
LEG_TILT_DEG = 30.0
LEG_UPRIGHT_S = 2.5  # until this long before touchdown,
LEG_LEVEL_S = 0.5  # levelling out by this long before it
LEG_GROUND_TILT_DEG = 3.0  # to this (the envelope: 5 deg)
LEG_NULL_S = 0.8  # the leg asks for no horizontal speed this long before touchdown
TRIM_MAX_G = 0.05  # the vertical descent's acceleration trim stays within this share of g0
# A vertical descent met this much faster than the descent speed [m/s] brakes at least at
# the constant deceleration that ends at the descent speed on the ground: the velocity
# loop alone (1/s) takes 12.5 m from 11.4 m/s to 3.5-3.8 m/s (six engines, engine 2 lost
# 6 s before the gate on the slowest engines, the turn at its ceiling: touched down at
# 3.51 m/s, the envelope 3.4). Once on, it stays on for the descent (dropped at 3.5 m/s
# the loop let the same flight meet the ground at 3.03). A gate met at its speed never
# comes near it.
VD_OVERSPEED_MPS = 1.0
# A planned braking (gt_short_plan) is planned on this share of the thrust it flies: the
# engines give less than the model asks near their top (six at 0.75 of 600 kN gave 432 kN
# balanced, not 450), and a plan on all of it fell behind at every update until the last
# seconds asked for 70 deg of tilt.
BRAKING_PLAN_SHARE = 0.9
# ... and begun only where the turn at its short ceiling meets the gate faster than this
# [m/s]: a gate met some 15 m/s fast is the vertical descent's to brake
# (VD_OVERSPEED_MPS); a plan begun for one (six engines, engine 3 stuck and shut 6 s
# before the gate, predicted at 10-20 m/s) turned the vehicle upright 60 m up and met the
# ground at 9 m/s across. Two engines lost in the turn meet it at 60-90 m/s.
BRAKING_PLAN_GATE_SPEED_MPS = 20.0
BRAKED_VD_TILT_DEG = 10.0  # the tilt of a vertical descent met from one: see _vertical
# ... whose velocity loop across flies at this share of ``vd_velocity_gain``. Why: its
# engines sit at their floor (it began above its schedule), so each moment comes with
# thrust, 240 kN where 90 kN was asked for on the four that balance a hover after 2 and 3
# were lost; the speed across then answered the tilt at 2.6 times the loop's gain, faster
# than the attitude loop, and the tilt swung between its 10 deg limits for 15 s in a pitch
# cycle whose thrust climbed the vehicle 150-290 m (on 0.06 s lags: propellant out).
BRAKED_VD_ACROSS_SHARE = 0.5
BRAKING_PLAN_MISS_MPS = 0.5  # a plan that misses the gate velocity by more: see _plan_braking
BRAKING_PLAN_SHARE_STEPS = 4  # bisections of the least share that meets: see _plan_braking
# A planned braking's direction turns no faster than this [deg/s], from the thrust axis
# where it begins. Planned again every update, the first interval's direction jumped by
# 25-30 deg; a set with little moment to one side (the six left by 6 and 8) could not
# follow, the loop asked seven times the moment there was, and the vehicle tumbled. At
# 10 deg/s pairs lost at 30 s fell behind their plans and climbed 900 m; at 20, six
# engines on lagging engines (0.13 s) met the gate at 5 m/s and braked to 0.7-1.2 m/s on
# the ground (session 20's six_new: 3 / 252 lost; 30 lands them).
BRAKING_SLEW_DEG_S = 30.0
# ... and slows to stop in the angle left on this share of the lit set's angular
# acceleration across (see Guidance._slewed): the rest is for the thrust the plan asks at
# the same time and the loop's tracking.
BRAKING_STOP_SHARE = 0.5
BRAKING_SLEW_GAP_S = 0.1  # a braking command this long after the last starts afresh
# The nearest plan without the margin (no plan keeps it) is made to a plane this far
# below the gate [m], and the gate altitude waits for it as the stall rule does while it
# has speed across to take out: to the gate plane itself it stopped the fall there and
# braked across at it, and the vehicle, a little below its plan, began the vertical
# descent at 60 m/s across (433 kN pairs lost at 39 s: 4 / 8 landed, 6 / 8 with this;
# at 40 s 0 / 8 and 2 / 8). The descent then begins at 5.5 m or higher.
BARE_BELOW_M = 7.0


class Phase(enum.IntEnum):
    """Flight phase. The integer is the history's ``phase`` code; ``label`` is the CLI's
    spelling (``--phase gravity-turn``)."""

    GRAVITY_TURN = 0
    VERTICAL_DESCENT = 1

    @property
    def label(self) -> str:
        return {0: "gravity-turn", 1: "vertical"}[int(self)]

    @classmethod
    def from_label(cls, text: str) -> Phase:
        for p in cls:
            if p.label == text:
                return p
        raise ValueError(f"phase {text!r}: must be one of {', '.join(PHASE_LABELS)}")


PHASE_LABELS = tuple(p.label for p in Phase)


def _flow(thrust_n: float, isp_s: float, g0: float) -> float:
    """Mass flow [kg/s] of ``thrust_n`` at ``isp_s``: none without thrust (no engine lit,
    every one locked out, whose specific impulse the model gives as 0)."""
    return thrust_n / (isp_s * g0) if isp_s > 0.0 else 0.0


class GuidanceCommand(NamedTuple):
    """What guidance asks of control and allocation.

    Attributes
    ----------
    phase : Phase
    direction : (3,) desired thrust axis (body +x), unit, inertial
    thrust_n : float
        Desired total thrust along body +x [N].
    throttle : float
        The same as a mean throttle of the lit engines [-].
    """

    phase: Phase
    direction: np.ndarray
    thrust_n: float
    throttle: float


def local_frame(r_m: np.ndarray) -> np.ndarray:
    """Unit local up at inertial position ``r_m``."""
    return r_m / norm(r_m)


def flight_path_angle(r_m: np.ndarray, v_rel_mps: np.ndarray) -> float:
    """Flight-path angle [rad] of planet-relative velocity above the local horizontal."""
    speed = norm(v_rel_mps)
    if speed < 1e-9:
        return -0.5 * math.pi
    return math.asin(max(-1.0, min(1.0, float(v_rel_mps @ local_frame(r_m)) / speed)))


def predict_gate_miss(throttle: np.ndarray, speed_mps: float, fpa_down_rad: float,
                      height_to_gate_m: float, mass_kg: float, thrust_full_n: float,
                      mdot_full_kgps: float, g_mps2: float, radius_m: float,
                      gate_speed_mps: float, max_steps: int = 400) -> np.ndarray:
    """Miss at the gate of constant-throttle gravity turns (point mass, spherical planet).

    Parameters
    ----------
    throttle : (k,)
        Candidate mean throttles [-].
    speed_mps, fpa_down_rad, height_to_gate_m, mass_kg
        Current planet-relative speed, angle of the velocity below the horizontal, height
        above the gate altitude and mass.
    thrust_full_n, mdot_full_kgps
        Total thrust and propellant flow at full throttle of the lit engines.
    g_mps2, radius_m
        Local gravity and radius (held constant over the prediction).
    gate_speed_mps
        Target speed at the gate.

    Returns
    -------
    (k,) miss in m^2/s^2, nearly linear in throttle near the root: ``v^2 - v_gate^2`` at
    the gate height where the turn reaches it first (positive: too little thrust); where
    the speed falls to the gate speed above the gate, ``-2 a_net h_left`` with the net
    deceleration there (negative: too much thrust). Both are the same kinetic-energy
    measure, so the function is continuous through zero.
    """
    thr = np.asarray(throttle, float)
    k = thr.size
    v = np.full(k, speed_mps)
    gam = np.full(k, fpa_down_rad)
    h = np.full(k, height_to_gate_m)
    m = np.full(k, mass_kg)
    miss = np.full(k, np.nan)
    live = np.ones(k, bool)
    t_go = 2.0 * max(height_to_gate_m, 0.0) / max(speed_mps * math.sin(max(fpa_down_rad, 0.05))
                                                  + gate_speed_mps, 1e-3)
    dt = min(max(t_go / 40.0, 0.02), 1.0)
    a_full = thr * thrust_full_n
    mdot = thr * mdot_full_kgps

    def deriv(v, gam, h, m):
        sg, cg = np.sin(gam), np.cos(gam)
        return (-a_full / m + g_mps2 * sg, g_mps2 * cg / np.maximum(v, 1e-3)
                - v * cg / (radius_m + h), -v * sg, -mdot)

    for _ in range(max_steps):
        dv, dg, dh, dm = deriv(v, gam, h, m)
        v2, g2, h2, m2 = deriv(v + 0.5 * dt * dv, gam + 0.5 * dt * dg, h + 0.5 * dt * dh,
                               m + 0.5 * dt * dm)
        vn, gn, hn, mn = v + dt * v2, np.minimum(gam + dt * g2, 0.5 * math.pi), \
            h + dt * h2, m + dt * m2
        hit_gate = live & (hn <= 0.0)
        slow = live & ~hit_gate & (vn <= gate_speed_mps)
        if hit_gate.any():
            f = h[hit_gate] / np.maximum(h[hit_gate] - hn[hit_gate], 1e-12)
            vg = v[hit_gate] + f * (vn[hit_gate] - v[hit_gate])
            miss[hit_gate] = vg * vg - gate_speed_mps ** 2
        if slow.any():
            f = (v[slow] - gate_speed_mps) / np.maximum(v[slow] - vn[slow], 1e-12)
            a_net = np.maximum(a_full[slow] / m[slow] - g_mps2, 0.1)
            miss[slow] = -2.0 * a_net * (h[slow] + f * (hn[slow] - h[slow]))
        live &= ~(hit_gate | slow)
        if not live.any():
            break
        v, gam, h, m = vn, gn, hn, mn
    miss[live] = -2.0 * g_mps2 * h[live]
    return miss


def solve_throttle(miss_fn, lo: float, hi: float, guess: float | None, n: int = 9) -> float:
    """Root of a decreasing miss function on [lo, hi] by vectorised grid passes.

    A narrow grid around ``guess`` is tried first (the root moves little between updates),
    then the full range; the bracketing pair is refined by a second grid and linear
    interpolation. Returns ``lo`` where even ``lo`` overshoots, ``hi`` where even ``hi``
    falls short.
    """
    spans = [(lo, hi)]
    if guess is not None:
        spans.insert(0, (max(lo, guess - 0.04), min(hi, guess + 0.04)))
    for a, b in spans:
        grid = np.linspace(a, b, n)
        f = miss_fn(grid)
        if f[0] > 0.0 >= f[-1]:
            break
        if (a, b) == (lo, hi):
            return lo if f[0] <= 0.0 else hi
    i = int(np.nonzero(f > 0.0)[0][-1])
    while grid[i + 1] - grid[i] > 0.011:  # the miss is smooth: interpolate below 1 %
        grid = np.linspace(grid[i], grid[i + 1], n)
        f = miss_fn(grid)
        i = int(np.nonzero(f > 0.0)[0][-1])
    a, b, fa, fb = grid[i], grid[i + 1], f[i], f[i + 1]
    return float(a + (b - a) * fa / (fa - fb))



class Guidance:
    """Gravity-turn and vertical-descent guidance.

    Parameters
    ----------
    cfg : GuidanceConfig
    planet : PlanetModel
    plane_normal_planet : (3,)
        Unit normal of the initial trajectory plane, planet-fixed axes at t = 0.
    compiled : bool
        Predict the gravity turn, and work out the state's kinematics and the turn's
        direction, with :mod:`gnc.guidance_kernels` (numba) instead of the reference
        :func:`predict_gate_miss` and the plain code here.
    """

    def __init__(self, cfg: GuidanceConfig, planet: PlanetModel,
                 plane_normal_planet: np.ndarray, compiled: bool = False):
        self.cfg = cfg
        self._kin = self._dir = None
        if compiled:
            from gnc import guidance_kernels as k
            # The kernels themselves, their scalar arguments made floats here once (the
            # wrappers' conversions cost a microsecond a step).
            predict, self._kin, self._dir = k.predict_gate_miss, k._kinematics_into, \
                k._turn_direction_into
            self._kin_args = (float(planet.rotation_radps), float(planet.site_radius_m))
            self._dir_gains = (float(cfg.crossrange_pos_gain), float(cfg.crossrange_vel_gain))
        else:
            predict = predict_gate_miss
        self._predict = predict
        self.planet = planet
        self.normal0 = np.asarray(plane_normal_planet, float)
        self.g0 = planet.g0_mps2
        self.phase = Phase.GRAVITY_TURN
        self._throttle: float | None = None
        self._next_update_s = -np.inf
        self._tilt_gt = math.tan(math.radians(cfg.crossrange_tilt_max_deg))
        self.terminal = False  # a terminal burn to the ground instead of the vertical descent
        self.vd_braking = False  # the descent met too fast: see VD_OVERSPEED_MPS
        self._terminal_leg = False  # below the gate of a terminal burn
        self._min_throttle = cfg.gt_throttle_min
        self._leg_min_thrust_n = 0.0
        # Largest share of the lit engines' full thrust they give with zero moment (1: all
        # of it); the flight software sets it from the plant model and, near the ceiling,
        # from the moment the attitude loop holds (gnc.held_moment).
        self.balanced_share = 1.0
        # The least thrust [N] the lit engines give with zero moment (0: not known), set
        # by the flight software with balanced_share; the vertical descent's floor.
        self.balanced_floor_n = 0.0
        # The same for the engines the vertical descent will fly (0: not known): whether
        # it can sink from a hover (see STALL_FLOOR_SHARE).
        self.descent_floor_n = 0.0
        self._cos_vd = math.cos(math.radians(cfg.vd_tilt_max_deg))
        self.vd_trim_mps2 = 0.0  # vertical acceleration error the descent adds back [m/s^2]
        # Set by the flight software when the last allocation left an axis unmet: the gap
        # is then the allocation's, not the model's, and the trim does not learn from it.
        self.allocation_unmet = False
        self._vd_last = None  # (time, relative velocity, acceleration expected) one step ago
        # What the accelerometer reads over what the model gives (gnc.thrust_trim), set by
        # the flight software each step: the turn's predictor flies the model's thrust
        # times this.
        self.thrust_scale = 1.0
        # The braking of a turn short of thrust (gt_short_plan): the plan, when it was
        # made, at which throttle, the horizontal it is planned along, how many made. It
        # begins at once, under an identification maneuver too: held off until the fit
        # was done it began 2 s late, and pairs lost at 32 s met the ground at 38 m/s
        # (begun at once they land, the fits as good: 0.0007-0.0009).
        self._braking = None
        self._braking_t0 = 0.0
        self._braking_top = 1.0
        self._braking_share = BRAKING_PLAN_SHARE
        self._braking_across = None
        self._braking_dir = None  # (direction commanded, time) on the last braking step
        self.braking_plans = 0
        # The angular acceleration [rad/s^2] the lit engines give about their weakest
        # axis across the thrust (0: not known), set by the flight software with
        # balanced_share: a planned braking's direction slows where the vehicle must stop
        # turning (see _slewed).
        self.turn_accel_radps2 = 0.0

    def terminal_burn(self, min_throttle: float, leg_min_thrust_n: float) -> None:
        """No hover is possible (a stuck engine that cannot shut, balanced by the others,
        gives more thrust than the weight): the vehicle can only decelerate. Guidance then
        flies the gravity turn (throttle at least ``min_throttle`` of the lit engines' full
        thrust, the smallest balanced share) to the gate at the speed from which a constant
        deceleration a little above the least the last leg's engines give
        (``leg_min_thrust_n``, balanced) ends at the descent speed on the ground, and from
        the gate the last leg (:meth:`_terminal`) instead of the hover-capable vertical
        descent. A vehicle below the gate flies the leg at once; the flight software
        chooses the leg's engines where it begins."""
        self.terminal = True
        self._braking = None  # the burn's own gate speed now: no braking plan to the gate
        self._min_throttle = max(self.cfg.gt_throttle_min, float(min_throttle))
        self._leg_min_thrust_n = float(leg_min_thrust_n)
        self.phase = Phase.GRAVITY_TURN
        self._next_update_s = -np.inf

    def replan(self) -> None:
        """Solve the turn's throttle again at the next command (the model changed), not at
        the next scheduled update."""
        self._next_update_s = -np.inf

    @property
    def braking(self) -> bool:
        """Flying a planned braking (a turn short of thrust: ``gt_short_plan``)."""
        return self._braking is not None

    @property
    def in_terminal_leg(self) -> bool:
        """Below the gate of a terminal burn (the flight software lights the leg's set)."""
        return self._terminal_leg

    def terminal_gate_speed(self, mass_kg: float, g_mps2: float) -> float:
        """Speed at the gate of a terminal burn [m/s] for the mass expected there."""
        c = self.cfg
        decel = TERMINAL_DECEL_MARGIN * max(self._leg_min_thrust_n / mass_kg - g_mps2, 0.0) \
            + 0.2
        return math.sqrt(c.descent_speed_mps ** 2 + 2.0 * decel * c.gate_altitude_m)

    def plane_normal(self, time_s: float) -> np.ndarray:
        """The trajectory plane's normal at ``time_s``, inertial (it turns with Mars)."""
        a = self.planet.rotation_radps * time_s
        c, s = math.cos(a), math.sin(a)
        n = self.normal0
        return np.array([c * n[0] - s * n[1], s * n[0] + c * n[1], n[2]])

    def command(self, nav: NavState, mass_kg: float, thrust_full_n: float,
                isp_s: float) -> GuidanceCommand:
        """Guidance command for the navigated state.

        Parameters
        ----------
        nav : NavState
        mass_kg : float
            Flight software's mass estimate.
        thrust_full_n : float
            Total thrust of the lit engines at full throttle, from the plant model.
        isp_s : float
            Effective specific impulse of the lit engines.
        """
        if self._kin is not None:
            up, v_rel = np.empty(3), np.empty(3)
            h, speed, r = self._kin(nav.r_m, nav.v_mps, *self._kin_args, up, v_rel)
        else:
            up = local_frame(nav.r_m)
            v_rel = self.planet.relative_velocity(nav.r_m, nav.v_mps)
            h = self.planet.altitude(nav.r_m)
            speed, r = norm(v_rel), norm(nav.r_m)
        if self.phase == Phase.GRAVITY_TURN and not self.terminal and \
                self._descent_begins(h, v_rel, up, mass_kg, r):
            self.phase = Phase.VERTICAL_DESCENT
        if self.phase == Phase.GRAVITY_TURN:
            return self._gravity_turn(nav, mass_kg, thrust_full_n, isp_s, up, v_rel, h, speed,
                                      r)
        return self._vertical(nav, mass_kg, thrust_full_n, up, v_rel)

    def _gravity_turn(self, nav, mass_kg, thrust_full_n, isp_s, up, v_rel, h, speed, r):
        cfg = self.cfg
        g = self.planet.mu_m3ps2 / (r * r)
        if self.terminal and h <= cfg.gate_altitude_m:
            self._terminal_leg = True
        if self._terminal_leg:
            return self._terminal(nav, mass_kg, thrust_full_n, up, v_rel, h)
        gate_h = cfg.gate_altitude_m
        # The mass at a terminal burn's gate: a fixed share of the current one is close
        # enough (the gate speed moves by a few per cent over the range).
        gate_v = (self.terminal_gate_speed(mass_kg * GATE_MASS_GUESS, g) if self.terminal
                  else cfg.gate_speed_mps)
        if nav.time_s >= self._next_update_s and h - gate_h > 1.0:
            self._next_update_s = nav.time_s + 1.0 / cfg.update_hz
            miss = self._turn_miss(nav, mass_kg, thrust_full_n, isp_s, v_rel, h, gate_v,
                                   self.thrust_scale)
            lo = self._min_throttle
            if self.terminal and miss(np.array([lo]))[0] < 0.0:
                # Even the least thrust of every engine lit slows the vehicle to the gate
                # speed above the gate: the leg (its smaller set) starts here.
                self._terminal_leg = True
                return self._terminal(nav, mass_kg, thrust_full_n, up, v_rel, h)
            hi = self._turn_ceiling(self.balanced_share)
            self._throttle = solve_throttle(miss, lo, hi, self._throttle)
            short = self._short_ceiling(self.balanced_share)
            if self._throttle >= hi and short > hi:
                # Even the ceiling reaches the gate fast (two engines lost in the turn,
                # 480 kN of six against the ~490 kN the turn brakes with): spend control
                # room rather than meet the gate at 20 m/s.
                self._throttle = solve_throttle(miss, lo, short, self._throttle)
            # The short ceiling is the ordinary one when it is off (never below it).
            if not self.terminal and (self._braking is not None or (
                    cfg.gt_short_plan and self._throttle >= short
                    and miss(np.array([short]))[0]
                    > BRAKING_PLAN_GATE_SPEED_MPS ** 2 - gate_v ** 2)):
                # Short even so: thrust against the velocity spends as much on the
                # horizontal speed as on the vertical. Fly the braking planned to the gate
                # velocity instead (gnc.braking_plan), planned again at each update.
                self._plan_braking(nav, mass_kg, thrust_full_n, isp_s, v_rel, up, h, r,
                                   short)
        if self._braking is not None:
            return self._braking_command(nav, mass_kg, thrust_full_n, v_rel, up)
        throttle = self._throttle if self._throttle is not None else cfg.gt_throttle_max
        thrust = throttle * thrust_full_n
        if self._dir is not None:
            d = np.empty(3)
            self._dir(nav.r_m, v_rel, speed, self.normal0,
                      float(self.planet.rotation_radps * nav.time_s), *self._dir_gains,
                      float(thrust / mass_kg), self._tilt_gt, d)
        else:
            d = self._turn_direction(nav.r_m, v_rel, speed, nav.time_s, thrust / mass_kg)
        return GuidanceCommand(Phase.GRAVITY_TURN, d, thrust, throttle)

    def _plan_braking(self, nav, mass_kg, thrust_full_n, isp_s, v_rel, up, h, r, top):
        """Plan the braking of a turn short of thrust at throttle ``top`` (see
        :mod:`gnc.braking_plan`), from the last plan's final time when there is one; none
        found, the turn flies its own direction again."""
        plan_braking = braking_plan.plan_braking

        g = self.planet.mu_m3ps2 / (r * r)
        v_up = float(v_rel @ up)
        v_h = v_rel - v_up * up
        # The horizontal the plans are made along: the velocity's at the first plan, kept
        # level (a direction taken afresh flips as the horizontal speed passes zero).
        e = v_h if self._braking_across is None else \
            self._braking_across - float(self._braking_across @ up) * up
        if norm(e) < 1e-6:
            return
        self._braking_across = e / norm(e)
        across = float(v_h @ self._braking_across)
        thrust = BRAKING_PLAN_SHARE * top * thrust_full_n * self.thrust_scale
        mdot = top * _flow(thrust_full_n, isp_s, self.g0)
        guess = None
        if self._braking is not None:
            guess = self._braking.t_f_s - (nav.time_s - self._braking_t0)
        args = (h - self.cfg.gate_altitude_m, across, v_up, self.cfg.gate_speed_mps, g,
                thrust / mass_kg, mdot / mass_kg)
        # The same problem on all of the thrust.
        on_all = (*args[:5], args[5] / BRAKING_PLAN_SHARE, args[6])
        plan = plan_braking(*args, t_guess_s=guess)
        if plan is None and guess is not None:
            plan = plan_braking(*args)  # the last plan's time no longer works: search all
        # The share of the thrust the plan is flown over (see _braking_command): a plan on
        # all of it that still misses keeps BRAKING_PLAN_SHARE, flown ahead of it as
        # session 23's was.
        share = BRAKING_PLAN_SHARE
        if plan is None or plan.gate_error_mps > BRAKING_PLAN_MISS_MPS:
            # Short on the share kept back: on all of it, if that meets the gate better
            # (two engines lost on one side, four of the six left lit: 380 kN flown, a
            # plan on 342 kN missed by 120 m/s).
            full = plan_braking(*on_all)
            if full is not None and (plan is None or
                                     full.gate_error_mps < plan.gate_error_mps):
                plan = full
            if full is not None and full.gate_error_mps <= BRAKING_PLAN_MISS_MPS:
                # All of it meets the gate: the least-propellant plan on it flies all of
                # it from the start, and one the engines fall short of for a second (a
                # 26 deg turn to the plan's direction cost 25 % of the thrust for 1.5 s)
                # misses for good. The least share that meets keeps the rest in hand.
                plan, share = braking_plan.least_share_plan(
                    full, *on_all, BRAKING_PLAN_SHARE, BRAKING_PLAN_SHARE_STEPS,
                    BRAKING_PLAN_MISS_MPS)
        if plan is None or plan.gate_error_mps > BRAKING_PLAN_MISS_MPS:
            # None meets the gate with the margin above its plane: the nearest on all the
            # thrust without it (kept off the plane, the doomed pairs lost at 40 s found
            # none at times in their last 65 m, and the turn's own direction met the
            # ground at 28-36 m/s down; without, some meet it at 2.5 m/s down).
            bare = plan_braking(on_all[0] + BARE_BELOW_M, *on_all[1:], margin_m=0.0)
            if bare is not None and (plan is None or
                                     bare.gate_error_mps < plan.gate_error_mps):
                plan, share = bare, BRAKING_PLAN_SHARE
        if plan is None:
            # No braking keeps above the gate plane now (seconds from it): the turn's own
            # direction, not a plan made for a state long gone.
            self._braking = None
            return
        self._braking, self._braking_t0 = plan, nav.time_s
        self._braking_top, self._braking_share = top, share
        self.braking_plans += 1

    def _descent_begins(self, h: float, v_rel, up, mass_kg: float, r: float) -> bool:
        """Whether the turn ends in the vertical descent now: at the gate, or stopped (or
        climbing) near it, since a vehicle that stops above the gate must still descend
        (gravity-turn guidance, which points against the velocity, would turn it over once
        the velocity reverses); neither while a planned braking still brakes across
        (:meth:`_braking_across_left`), down to ``BARE_BELOW_M`` under the gate."""
        gate = self.cfg.gate_altitude_m
        at_gate = h <= gate
        stalled = h <= STALL_GATE_FACTOR * gate and float(v_rel @ up) >= -STALL_DESCENT_MPS
        if not (at_gate or stalled):
            return False
        if at_gate and h <= gate - BARE_BELOW_M:
            return True
        return not self._braking_across_left(v_rel, up, mass_kg, r)

    def _braking_across_left(self, v_rel, up, mass_kg: float, r: float) -> bool:
        """Whether a planned braking flies, the horizontal speed is still above
        ``STALL_ACROSS_MPS`` (the plan descends to the gate plane once it has taken it
        out; the gate altitude ends the turn there) and the vertical descent's engines
        can sink from a hover (``STALL_FLOOR_SHARE``)."""
        if self._braking is None:
            return False
        weight = mass_kg * self.planet.mu_m3ps2 / (r * r)
        if not self.descent_floor_n < STALL_FLOOR_SHARE * weight:
            return False
        return norm(v_rel - dot(v_rel, up) * up) > STALL_ACROSS_MPS

    def _braking_command(self, nav, mass_kg, thrust_full_n, v_rel, up):
        """The planned braking's command now: its interval's direction (the cross-range
        law on top, as in the turn) and thrust, within the turn's throttle range."""
        elapsed = nav.time_s - self._braking_t0
        a = self._braking.accel_at(elapsed)
        full = thrust_full_n * self.thrust_scale
        # The plan kept a share of the thrust back: flown on all of it, the vehicle brakes
        # ahead of the plan, and the next plan starts from there. Not in its descent to the
        # gate plane (the last PLANE_MARGIN_M at the gate speed), far below the top: there
        # the extra thrust floated the vehicle 19 m above the gate and took the speed
        # across through zero (5 m/s the other way there, 1.75 on the ground).
        share = self._braking_share
        descent_s = braking_plan.PLANE_MARGIN_M / max(self.cfg.gate_speed_mps, 0.1)
        if self._braking.t_f_s - elapsed < descent_s:
            share = 1.0
        throttle = min(max(norm(a) * mass_kg / max(full, 1e-9) / share,
                           self._min_throttle), self._braking_top)
        d = a[0] * self._braking_across + a[1] * up
        d = d / max(norm(d), 1e-12) if norm(d) > 1e-9 else up.copy()
        thrust = throttle * thrust_full_n
        d = self._cross_range(d, nav.r_m, v_rel, nav.time_s, thrust / mass_kg)
        return GuidanceCommand(Phase.GRAVITY_TURN, self._slewed(d, nav), thrust, throttle)

    def _slewed(self, d, nav):
        """Unit direction ``d`` reached from the last braking command's by turning at most
        ``BRAKING_SLEW_DEG_S`` since (from the thrust axis, body +x, on a braking's first
        command or one more than ``BRAKING_SLEW_GAP_S`` after the last), and no faster
        than the vehicle can stop turning in the angle left to ``d``: the rate whose
        stopping angle at ``BRAKING_STOP_SHARE`` of ``turn_accel_radps2`` is that angle.
        Why: four engines that balance a hover (1, 4, 5, 8 after 2 and 3 were lost) give
        0.5 rad/s^2 across; turned upright at 30 deg/s at a hover's end they need 17 deg
        to stop, the loop saturated past vertical by 20-60 deg, and the descent began on
        a pitch limit cycle whose thrust climbed the vehicle 100-190 m (propellant out)."""
        last = self._braking_dir
        if last is None or not 0.0 <= nav.time_s - last[1] <= BRAKING_SLEW_GAP_S:
            axis = np.asarray(nav.dcm, float)[:, 0]
            last = (axis / norm(axis), nav.time_s)
        start, t0 = last
        c = max(-1.0, min(1.0, dot(start, d)))
        left = math.acos(c)
        rate = math.radians(BRAKING_SLEW_DEG_S)
        if self.turn_accel_radps2 > 0.0:
            rate = min(rate, math.sqrt(2.0 * BRAKING_STOP_SHARE * self.turn_accel_radps2
                                       * left))
        step = rate * (nav.time_s - t0)
        if left > step:
            across = d - c * start  # the turn's plane: from start towards d
            size = norm(across)
            if size > 1e-12:  # (d opposite start: no plane, keep start this step)
                d = math.cos(step) * start + math.sin(step) * (across / size)
            else:
                d = start.copy()
        self._braking_dir = (d, nav.time_s)
        return d

    def _cross_range(self, d, r_m, v_rel, time_s: float, a_t: float):
        """Direction ``d`` tilted across the plane by the cross-range law (at most
        ``crossrange_tilt_max_deg`` of the thrust acceleration ``a_t``)."""
        cfg = self.cfg
        n = self.plane_normal(time_s)
        # Dot products in index order, as the compiled twin's: the cross-range offset is
        # a small difference of megametre components, and BLAS rounds it CPU by CPU.
        y_c = dot(r_m, n)
        v_c = dot(v_rel, n)
        a_lat = -(cfg.crossrange_pos_gain * y_c + cfg.crossrange_vel_gain * v_c)
        if a_t > 0.0:
            lim = a_t * self._tilt_gt
            a_lat = max(-lim, min(lim, a_lat))
            share = a_lat / a_t
        else:
            # No thrust (every engine locked out): the clipped share's limit as the thrust
            # falls to zero, not a division by it.
            share = math.copysign(self._tilt_gt, a_lat) if a_lat != 0.0 else 0.0
        d = d + (share - dot(d, n)) * n
        return d / norm(d)

    def _turn_direction(self, r_m, v_rel, speed: float, time_s: float, a_t: float):
        """Against the relative velocity, tilted across the plane by the cross-range law
        (:meth:`_cross_range`)."""
        return self._cross_range(-v_rel / max(speed, 1e-9), r_m, v_rel, time_s, a_t)

    def _turn_miss(self, nav, mass_kg, thrust_full_n, isp_s, v_rel, h, gate_v,
                   thrust_scale: float = 1.0):
        """The gate miss of constant-throttle turns from the navigated state, as a
        function of the throttle (see :func:`predict_gate_miss`); the thrust is the
        model's times ``thrust_scale`` (the accelerometer's trim), the flow the model's."""
        r = norm(nav.r_m)
        g = self.planet.mu_m3ps2 / (r * r)
        speed = norm(v_rel)
        fpa_down = -flight_path_angle(nav.r_m, v_rel)
        mdot_full = _flow(thrust_full_n, isp_s, self.g0)
        height = h - self.cfg.gate_altitude_m

        thrust = thrust_full_n * thrust_scale

        def miss(thr):
            return self._predict(thr, speed, fpa_down, height, mass_kg, thrust,
                                 mdot_full, g, r, gate_v)
        return miss

    def near_ceiling(self, margin: float) -> bool:
        """Whether the turn's last throttle is within ``margin`` of its ceiling (the
        gravity turn only)."""
        return self.phase == Phase.GRAVITY_TURN and self._throttle is not None and \
            self._throttle >= self._turn_ceiling(self.balanced_share) - margin

    def _turn_ceiling(self, balanced_share: float) -> float:
        """The turn's highest throttle: no more than the lit engines give balanced (two
        engines lost on one side leave 343 kN of 600; the plan would be met by 0.8 x 600
        and the vehicle would reach the gate fast)."""
        return max(min(self.cfg.gt_throttle_max, balanced_share), self._min_throttle)

    def _short_ceiling(self, balanced_share: float) -> float:
        """The highest throttle of a turn short of thrust (``gt_throttle_short_max``, not
        above the balanced share), or the ordinary ceiling when that is off."""
        cap = self.cfg.gt_throttle_short_max
        if cap <= self.cfg.gt_throttle_max:
            return self._turn_ceiling(balanced_share)
        return max(min(cap, balanced_share), self._min_throttle)

    def turn_spare_throttle(self, nav: NavState, mass_kg: float, thrust_full_n: float,
                            isp_s: float, balanced_share: float) -> float:
        """The throttle the turn has to spare [-, share of ``thrust_full_n``] with lit
        engines of that full thrust and balanced share: its ceiling less the constant
        throttle that reaches the gate at the gate speed (negative: the ceiling falls
        short; the ceiling itself outside the gravity turn)."""
        hi = self._turn_ceiling(balanced_share)
        h = self.planet.altitude(nav.r_m)
        if self.phase != Phase.GRAVITY_TURN or self.terminal or \
                h - self.cfg.gate_altitude_m <= 1.0:
            return hi
        v_rel = self.planet.relative_velocity(nav.r_m, nav.v_mps)
        miss = self._turn_miss(nav, mass_kg, thrust_full_n, isp_s, v_rel, h,
                               self.cfg.gate_speed_mps)
        lower = max(hi - 0.05, self._min_throttle)
        f = miss(np.array([lower, hi]))
        if f[1] > 0.0:
            # Short even at the ceiling: how far, as the throttle that many m^2/s^2 of
            # miss would take at the local slope.
            slope = (f[0] - f[1]) / max(hi - lower, 1e-9)
            return -float(f[1]) / max(slope, 1e-9)
        return hi - solve_throttle(miss, self._min_throttle, hi, self._throttle)

    def _tan_tilt_max(self, h: float, leg_time_to_go_s: float | None = None,
                      top_deg: float | None = None) -> float:
        """Tangent of the tilt the vertical descent may ask for at height ``h``: its
        ``vd_tilt_max_deg``, shrinking in the last ``LEVEL_HEIGHT_M`` to ``LEVEL_TILT_DEG``
        on the ground. A little horizontal speed is inside the envelope; a vehicle still
        tilted to null it when it touches down is not.

        ``leg_time_to_go_s``: a terminal burn's last leg, ``t_go`` seconds from the
        ground. It has seconds, not a descent, to take out the gravity turn's horizontal
        speed: up to ``LEG_TILT_DEG`` until ``LEG_UPRIGHT_S`` before touchdown, then
        levelling out to ``LEG_GROUND_TILT_DEG`` at ``LEG_LEVEL_S``. A schedule in height
        took the tilt away while the speed was still high and the ground seconds off (a
        failure 2 s before the gate met the ground at 2-3 m/s across)."""
        top = math.acos(self._cos_vd) if top_deg is None else math.radians(top_deg)
        if leg_time_to_go_s is not None:
            low = math.radians(LEG_GROUND_TILT_DEG)
            f = min(max((leg_time_to_go_s - LEG_LEVEL_S) / (LEG_UPRIGHT_S - LEG_LEVEL_S),
                        0.0), 1.0)
            return math.tan(low + (max(math.radians(LEG_TILT_DEG), top) - low) * f)
        low = min(top, math.radians(LEVEL_TILT_DEG))
        f = min(max(h / LEVEL_HEIGHT_M, 0.0), 1.0)
        return math.tan(low + (top - low) * f)

    def leg_deceleration_mps2(self, v_down_mps: float, h_m: float) -> float:
        """The constant deceleration [m/s^2] that takes the descent rate ``v_down_mps``
        [m/s] at height ``h_m`` [m] to the descent speed on the ground (a terminal burn's
        last leg; the flight software chooses the leg's engines for it)."""
        v_td = self.cfg.descent_speed_mps
        return (v_down_mps * abs(v_down_mps) - v_td ** 2) / (2.0 * max(h_m, 0.5))

    def _terminal(self, nav, mass_kg, thrust_full_n, up, v_rel, h):
        """The last leg of a terminal burn: the constant deceleration that ends at the
        descent speed on the ground, the horizontal speed taken out by ``LEG_NULL_S``
        before touchdown within the leg's tilt schedule (:meth:`_tan_tilt_max`), upright
        at the end."""
        cfg = self.cfg
        g = norm(self.planet.gravity(nav.r_m))
        v_down = -float(v_rel @ up)
        a_up = max(g + self.leg_deceleration_mps2(v_down, h), 0.1)
        # Seconds to the ground at that deceleration, and the horizontal deceleration that
        # takes the horizontal speed out LEG_NULL_S before it: no more tilt than needed
        # (turning costs a stuck engine's set thrust it may not have to spare), and all
        # that is needed while there is time; at the end no more than the descent's own
        # gain (the last few tenths of a m/s are inside the envelope, the turn to chase
        # them is not).
        t_go = 2.0 * max(h, 0.0) / max(v_down + cfg.descent_speed_mps, 0.1)
        a_h = -(v_rel + v_down * up) / max(t_go - LEG_NULL_S, 1.0 / cfg.vd_velocity_gain)
        return self._upright(Phase.GRAVITY_TURN, a_up, a_h, up, h, mass_kg, thrust_full_n,
                             leg_time_to_go_s=t_go)

    def _upright(self, phase, a_up: float, a_h, up, h: float, mass_kg: float,
                 thrust_full_n: float, leg_time_to_go_s: float | None = None,
                 top_deg: float | None = None) -> GuidanceCommand:
        """The command for acceleration ``a_up`` along ``up`` and ``a_h`` across it, the
        tilt limited by :meth:`_tan_tilt_max` at height ``h`` (``top_deg``: instead of
        ``vd_tilt_max_deg``)."""
        tan_max = self._tan_tilt_max(h, leg_time_to_go_s, top_deg)
        ah = norm(a_h)
        if ah > a_up * tan_max:
            a_h = a_h * (a_up * tan_max / ah)
        d = a_up * up + a_h
        thrust = mass_kg * norm(d)
        return GuidanceCommand(phase, d / norm(d), thrust, thrust / max(thrust_full_n, 1e-9))

    def _vertical(self, nav, mass_kg, thrust_full_n, up, v_rel):
        cfg = self.cfg
        g_vec = self.planet.gravity(nav.r_m)
        g, h = norm(g_vec), self.planet.altitude(nav.r_m)
        speed = self.descent_speed_at(h)
        v_ref = -speed * up
        a_cmd = -g_vec + cfg.vd_velocity_gain * (v_ref - v_rel)
        v_down = -float(v_rel @ up)
        # The schedule's own deceleration along the way (d speed / dt = a v_down / speed),
        # fed forward: the loop alone lags it by a / gain, 1 m/s at the gate.
        ff = cfg.vd_high_decel_mps2 * max(v_down, 0.0) / speed \
            if cfg.descent_speed_mps < speed < cfg.vd_high_speed_max_mps else 0.0
        a_up = float(a_cmd @ up) + ff - self._accel_trim(nav.time_s, v_rel, up)
        a_up = max(a_up, self._vd_floor_accel(mass_kg, g))
        self.vd_braking |= v_down > speed + VD_OVERSPEED_MPS
        if self.vd_braking:
            a_up = max(a_up, g + self.leg_deceleration_mps2(v_down, h))
        a_h = a_cmd - float(a_cmd @ up) * up
        if self.braking_plans:
            a_h = a_h * BRAKED_VD_ACROSS_SHARE
        # A descent met from a planned braking (gt_short_plan) may meet the gate with a few
        # m/s across: it may tilt up to BRAKED_VD_TILT_DEG to take them out. (The terminal
        # leg's 30 deg let 1.3 m/s tilt it 20 deg at the loop's 1/s, and it climbed away;
        # switched off below a speed, the allowance jumped and the attitude cycled.)
        top = BRAKED_VD_TILT_DEG if self.braking_plans else None
        cmd = self._upright(Phase.VERTICAL_DESCENT, max(a_up, 0.1), a_h, up, h, mass_kg,
                            thrust_full_n, top_deg=top)
        # What the command should do to the velocity, to be compared with what it did.
        free = 0.25 < cmd.throttle < 0.95 and a_up > 0.1
        expected = cmd.direction * (cmd.thrust_n / mass_kg) + g_vec
        self._vd_last = (nav.time_s, v_rel, expected, free)
        return cmd

    def descent_speed_at(self, h_m: float) -> float:
        """The vertical descent's sink speed [m/s] at height ``h_m`` [m]: ``descent_speed_mps``
        at and below the gate altitude; above it (``vd_high_decel_mps2`` on) the speed from
        which that deceleration ends at the descent speed at the gate altitude, at most
        ``vd_high_speed_max_mps``."""
        c = self.cfg
        v = c.descent_speed_mps
        above = h_m - c.gate_altitude_m
        if c.vd_high_decel_mps2 <= 0.0 or above <= 0.0:
            return v
        return max(v, min(c.vd_high_speed_max_mps,
                          math.sqrt(v * v + 2.0 * c.vd_high_decel_mps2 * above)))

    def descent_time_s(self, h_m: float) -> float:
        """Time [s] the vertical descent takes from height ``h_m`` [m] to the ground at
        :meth:`descent_speed_at` (the integral of 1 / speed over height, in closed form)."""
        c = self.cfg
        v, h = c.descent_speed_mps, max(h_m, 0.0)
        gate, a = c.gate_altitude_m, c.vd_high_decel_mps2
        if a <= 0.0 or h <= gate:
            return h / v
        v_top = max(c.vd_high_speed_max_mps, v)
        top = gate + (v_top * v_top - v * v) / (2.0 * a)  # where the schedule meets its cap
        if h <= top:
            return gate / v + (math.sqrt(v * v + 2.0 * a * (h - gate)) - v) / a
        return gate / v + (v_top - v) / a + (h - top) / v_top

    def _vd_floor_accel(self, mass_kg: float, g_mps2: float) -> float:
        """The least upward acceleration [m/s^2] the vertical descent asks for:
        ``vd_floor_ratio`` times the lit set's least balanced thrust over the mass, at most
        halfway from that to gravity (0 when switched off or the floor is unknown).

        Why: a descent slower than its speed asks for less thrust than the set's floor;
        every engine then sits at it, and the pitch and yaw moment, made only by throttling
        some engines up, is gone. The attitude drifts until its error outweighs the thrust
        error in the allocation, the moment then comes with a burst of thrust that stops
        the descent again, and the cycle repeats: four of six engines lagging 0.11-0.13 s
        sank at 0.5-1.3 m/s in a +-4 deg limit cycle and touched down under the envelope's
        1.4 m/s. Asking a little above the floor keeps some moment at hand."""
        ratio = self.cfg.vd_floor_ratio
        floor = self.balanced_floor_n / mass_kg
        if ratio <= 0.0 or not floor > 0.0:
            return 0.0
        return min(ratio * floor, floor + 0.5 * max(g_mps2 - floor, 0.0))

    def _accel_trim(self, time_s: float, v_rel, up) -> float:
        """The vertical acceleration error [m/s^2] (navigated minus expected), filtered
        over ``vd_accel_trim_time_s``: a thrust model a few per cent off, or a mass
        estimate, would otherwise leave the proportional velocity loop a steady speed
        error of that error over its gain at touchdown. It learns only while the last
        command was inside the throttle range and its allocation met every axis (no
        wind-up at a limit, and no learning from an allocation that traded thrust for
        moment) and is bounded by ``TRIM_MAX_G`` of the gravity; the velocity loop's
        response to the speed it meets at the gate is unchanged."""
        tau = self.cfg.vd_accel_trim_time_s
        last = self._vd_last
        if tau <= 0.0 or last is None:
            return self.vd_trim_mps2
        t0, v0, expected, free = last
        dt = time_s - t0
        # allocation_unmet is that of the last command's allocation: the one whose effect
        # the velocity change since measures.
        if free and not self.allocation_unmet and dt > 0.0:
            err = float(((v_rel - v0) / dt - expected) @ up)
            trim = self.vd_trim_mps2 + min(dt / tau, 1.0) * (err - self.vd_trim_mps2)
            lim = TRIM_MAX_G * self.g0
            self.vd_trim_mps2 = min(max(trim, -lim), lim)
        return self.vd_trim_mps2
