"""Engines as they really are: clipping to their throttle range, dynamics and failures.

Between the (clipped) command and the thrust each engine has, in this order, a dead time
(whole physics steps), a slew-rate limit and a first-order lag. The lag is discretised
exactly for a command held over the step (zero-order hold): the state at the end of the
step is ``u + (x0 - u) e^{-dt/tau}`` and the thrust applied over the step is the step's
exact mean ``u + (x0 - u) tau/dt (1 - e^{-dt/tau})``, so the impulse is exact whatever the
step size.
"""

from __future__ import annotations

import bisect
import math
from typing import NamedTuple

import numpy as np

from gnc.config import FailureConfig
from gnc.planet import G0_MPS2
from gnc.vehicle import EngineGeometry


class EngineOutput(NamedTuple):
    """What the engines did over one step.

    Attributes
    ----------
    throttle : (n,) throttle each engine actually flew [-] (thrust over max thrust)
    thrust_n : (n,) [N]
    force_b : (3,) total force, body axes [N]
    moment_b : (3,) total moment about the CoM, body axes [N m]
    mdot_kgps : float, propellant flow [kg/s]
    clipped : (n,) bool, lit engines whose command left their throttle range
    clip_amount : (n,) |command - clipped command| [-]
    """

    throttle: np.ndarray
    thrust_n: np.ndarray
    force_b: np.ndarray
    moment_b: np.ndarray
    mdot_kgps: float
    clipped: np.ndarray
    clip_amount: np.ndarray


class Engines:
    """The engine set with an optional single failure.

    Parameters
    ----------
    geom : EngineGeometry
    lag_s : float or (n,)
        First-order throttle lag time constant of every engine, or of each (0 = none) [s].
    g0_mps2 : float
        Standard gravity for the propellant flow [m/s^2].
    failure : FailureConfig or sequence of them, optional
        The failures applied in time (the truth of ``gnc.config.FailureConfig``'s modes):
        ``loss`` no thrust, ``stuck`` full thrust whatever the command (shut only by a
        lockout if ``can_shut_down``), ``partial`` ``efficiency`` of the commanded thrust.
    delay_steps : int
        Dead time in physics steps.
    rate_limit_per_s : float
        Throttle slew limit [1/s] (0 = none).
    compiled : bool
        Step with :func:`sim.compiled.engine_step` (numba), the same arithmetic; the
        plain code here stays the reference (tests/sim/test_compiled.py holds them
        together).
    """

    def __init__(self, geom: EngineGeometry, lag_s=0.0, g0_mps2: float = G0_MPS2,
                 failure=None, delay_steps: int = 0, rate_limit_per_s: float = 0.0,
                 compiled: bool = False):
        self.geom = geom
        self.lags = np.broadcast_to(np.asarray(lag_s, float), (geom.n,)).copy()
        self.lag_s = float(self.lags.max(initial=0.0))  # 0: no lag on any engine
        self.delay_steps = int(delay_steps)
        self.rate = float(rate_limit_per_s)
        self._queue: list[np.ndarray] = []  # commands waiting out the dead time
        self._slewed: np.ndarray | None = None
        self._static = self.lag_s == 0.0 and self.delay_steps == 0 and self.rate == 0.0
        self.g0 = g0_mps2
        if failure is None:
            failures = ()
        elif isinstance(failure, FailureConfig):
            failures = (failure,)
        else:
            failures = tuple(failure)
        self.failures = tuple(f for f in failures if f.engine)  # applied in time order
        self.failures = tuple(sorted(self.failures, key=lambda f: f.time_s))
        self._failure_times = [f.time_s for f in self.failures]  # sorted, for failed()
        self.state = np.zeros(geom.n)  # lagged throttle
        self._started = False
        self._last = None  # (command, lit, failed, output) of the last step
        self._force_per_n = geom.direction
        self._moment_per_n = np.cross(geom.position_m, geom.direction)
        self._flow_per_n = 1.0 / (geom.isp_s * g0_mps2)
        # The compiled step's arguments after the command, lit set and step (its state
        # lives in them), or None for the plain model.
        self._kernel = self._compiled_arguments() if compiled else None
        if self._kernel is not None:
            from sim.compiled import engine_step

            self._engine_step = engine_step
            self.state = self._kernel[1][0]  # the kernel's lagged throttle, a view

    def _compiled_arguments(self) -> tuple:
        """``(params, state, memory, queue, delay_steps, rate, failures)``: what
        :func:`sim.compiled.engine_step` reads and keeps its state in."""
        from sim import compiled

        g, n = self.geom, self.geom.n
        return (compiled.pack_engines(g.throttle_min, g.throttle_max, self.lags,
                                      g.max_thrust_n, self._flow_per_n, self._force_per_n,
                                      self._moment_per_n),
                np.zeros((2, n)), np.zeros(3), np.zeros((self.delay_steps + 1, n)),
                self.delay_steps, self.rate, compiled.pack_failures(self.failures))

    def failed(self, time_s: float) -> int:
        """How many of the failures have begun by ``time_s``."""
        return bisect.bisect_right(self._failure_times, time_s)

    def step(self, command: np.ndarray, lit: np.ndarray, time_s: float,
             dt_s: float, propellant_kg: float = math.inf) -> EngineOutput:
        """Thrust over the step that starts at ``time_s``.

        ``propellant_kg`` is what is left in the tanks: the engines (a stuck one too)
        burn at most that over the step, so the mass never falls below the dry mass, and
        with empty tanks they give no thrust.
        """
        out = self._step_full(command, lit, time_s, dt_s)
        burn = out.mdot_kgps * dt_s
        if burn <= propellant_kg:
            return out
        f = max(propellant_kg, 0.0) / burn  # the last drop: a fraction of the step's thrust
        return EngineOutput(out.throttle * f, out.thrust_n * f, out.force_b * f,
                            out.moment_b * f, out.mdot_kgps * f, out.clipped, out.clip_amount)

    def _step_full(self, command, lit, time_s: float, dt_s: float) -> EngineOutput:
        failed = self.failed(time_s)
        if self._kernel is not None:
            return self._step_compiled(command, lit, failed, dt_s)
        if self._static and self._last is not None:
            # Zero-order hold: the command is held over several physics steps, and without
            # a lag the output is the same until the command or the failure state changes.
            cmd0, lit0, failed0, out0 = self._last
            if failed == failed0 and np.array_equal(command, cmd0) and np.array_equal(lit, lit0):
                return out0
        out = self._step(command, lit, failed, dt_s)
        if self._static:
            self._last = (np.array(command, float), np.array(lit, bool), failed, out)
        return out

    def _step(self, command, lit, failed: int, dt_s: float) -> EngineOutput:
        g = self.geom
        lo, hi = g.throttle_min, g.throttle_max
        target = np.where(lit, np.clip(command, lo, hi), 0.0)
        clipped = lit & ((command < lo - 1e-9) | (command > hi + 1e-9))
        amount = np.where(clipped, np.abs(command - target), 0.0)
        throttle = self._dynamics(target, dt_s)
        for f in self.failures[:failed]:
            i = f.engine - 1
            if f.mode == "loss":
                throttle[i] = 0.0
            elif f.mode == "stuck":
                throttle[i] = hi[i] if (lit[i] or not f.can_shut_down) else 0.0
            else:
                throttle[i] *= f.efficiency
        thrust = throttle * g.max_thrust_n
        return EngineOutput(throttle, thrust, thrust @ self._force_per_n,
                            thrust @ self._moment_per_n, float(thrust @ self._flow_per_n),
                            clipped, amount)

    def kernel_state(self) -> tuple:
        """What :func:`sim.compiled.engine_step` takes after the command, lit set and step:
        ``(params, state, memory, queue, delay_steps, rate, failures)`` (compiled only)."""
        return self._kernel

    def _step_compiled(self, command, lit, failed: int, dt_s: float) -> EngineOutput:
        n = self.geom.n
        out, clipped, wrench = np.empty((3, n)), np.empty(n, np.bool_), np.empty(7)
        params, state, memory, queue, delay, rate, failures = self._kernel
        self._engine_step(np.asarray(command, float), np.asarray(lit, np.bool_), params,
                          float(dt_s), state, memory, queue, delay, rate, failures, failed,
                          out, clipped, wrench)
        return output_of(out, clipped, wrench)

    def _dynamics(self, target: np.ndarray, dt_s: float) -> np.ndarray:
        """Dead time, slew limit, lag; returns the throttle flown over this step (its exact
        mean). The engines start settled on their first command."""
        if self._static:
            self.state = target.copy()
            return self.state.copy()
        if self.delay_steps:
            self._queue.append(target.copy())
            # Until the dead time has passed the engines hold their first command.
            target = self._queue.pop(0) if len(self._queue) > self.delay_steps else \
                self._queue[0]
        if self.rate > 0.0:
            if self._slewed is None:
                self._slewed = target.copy()
            step = self.rate * dt_s
            self._slewed = self._slewed + np.clip(target - self._slewed, -step, step)
            target = self._slewed
        if not self._started:
            self.state = target.copy()
            self._started = True
            return self.state.copy()
        x0 = self.state
        with np.errstate(divide="ignore", invalid="ignore"):
            decay = np.where(self.lags > 0, np.exp(-dt_s / np.where(self.lags > 0, self.lags,
                                                                    1.0)), 0.0)
            # Mean of u + (x0 - u) e^{-t/tau} over the step; the no-lag engines give u.
            mean_gain = np.where(self.lags > 0, self.lags / dt_s * (1.0 - decay), 0.0)
        self.state = target + (x0 - target) * decay
        return target + (x0 - target) * mean_gain


def output_of(out: np.ndarray, clipped: np.ndarray, wrench: np.ndarray) -> EngineOutput:
    """The :class:`EngineOutput` of :func:`sim.compiled.engine_step`'s arrays (views)."""
    return EngineOutput(out[0], out[1], wrench[0:3], wrench[3:6], float(wrench[6]), clipped,
                        out[2])
