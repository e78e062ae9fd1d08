"""Engines as they really are: clipping to their throttle range, lag and failures."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gnc.vehicle import EngineGeometry


@dataclass(frozen=True)
class EngineOutput:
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
    lag_s : float
        First-order throttle lag time constant (0 = none) [s].
    g0_mps2 : float
    failure_engine : int
        0-based index of the failed engine, or -1 for none.
    failure_mode : str
        ``loss`` (no thrust), ``stuck`` (full thrust whatever the command), ``partial``
        (``failure_efficiency`` of the commanded thrust).
    failure_time_s : float
    failure_efficiency : float
    can_shut_down : bool
        Whether a stuck engine still shuts when the flight software closes it.
    """

    def __init__(self, geom: EngineGeometry, lag_s: float = 0.0, g0_mps2: float = 9.80665,
                 failure_engine: int = -1, failure_mode: str = "loss",
                 failure_time_s: float = math.inf, failure_efficiency: float = 0.5,
                 can_shut_down: bool = True):
        self.geom = geom
        self.lag_s = lag_s
        self.g0 = g0_mps2
        self.fail = failure_engine
        self.mode = failure_mode
        self.t_fail = failure_time_s
        self.eff = failure_efficiency
        self.can_shut_down = can_shut_down
        self.state = np.zeros(geom.n)  # lagged throttle
        self._started = False
        self._last = None  # (command, lit, failed, output) of the last step
        self._force_per_n = geom.direction
        self._moment_per_n = np.cross(geom.position_m, geom.direction)
        self._flow_per_n = 1.0 / (geom.isp_s * g0_mps2)

    def failed(self, time_s: float) -> bool:
        return self.fail >= 0 and time_s >= self.t_fail

    def step(self, command: np.ndarray, lit: np.ndarray, time_s: float,
             dt_s: float) -> EngineOutput:
        """Thrust over the step that starts at ``time_s``."""
        failed = self.failed(time_s)
        if self.lag_s == 0.0 and self._last is not None:
            # Zero-order hold: the command is held over several physics steps, and without
            # a lag the output is the same until the command or the failure state changes.
            cmd0, lit0, failed0, out0 = self._last
            if failed == failed0 and np.array_equal(command, cmd0) and np.array_equal(lit, lit0):
                return out0
        out = self._step(command, lit, failed, dt_s)
        if self.lag_s == 0.0:
            self._last = (np.array(command, float), np.array(lit, bool), failed, out)
        return out

    def _step(self, command, lit, failed: bool, dt_s: float) -> EngineOutput:
        g = self.geom
        lo, hi = g.throttle_min, g.throttle_max
        target = np.where(lit, np.clip(command, lo, hi), 0.0)
        clipped = lit & ((command < lo - 1e-9) | (command > hi + 1e-9))
        amount = np.where(clipped, np.abs(command - target), 0.0)
        if self.lag_s > 0.0 and self._started:
            self.state = self.state + (target - self.state) * (1.0 - math.exp(-dt_s / self.lag_s))
        else:
            self.state = target.copy()
        self._started = True
        throttle = self.state.copy()
        if failed:
            i = self.fail
            if self.mode == "loss":
                throttle[i] = 0.0
            elif self.mode == "stuck":
                throttle[i] = hi[i] if (lit[i] or not self.can_shut_down) else 0.0
            else:
                throttle[i] *= self.eff
        thrust = throttle * g.max_thrust_n
        return EngineOutput(throttle, thrust, thrust @ self._force_per_n,
                            thrust @ self._moment_per_n, float(thrust @ self._flow_per_n),
                            clipped, amount)
