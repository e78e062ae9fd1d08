"""The pitch and yaw loops: controller, sample-and-hold delay, engine lag, allocation gain.

``L(s) = g A(s) C(s) P(s)``, ``P = 1/s^2``, ``C = (kd s^2 + kp s + ki) / s``,
``A(s) = e^{-s tau} / (lag s + 1)``, times the controller's lag compensation
``(tau_c s + 1) / (r tau_c s + 1)`` when it has one (see :mod:`gnc.linear_analysis`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import control
import numpy as np

from gnc.control import Gains
from gnc.guidance import Phase

if TYPE_CHECKING:
    from gnc.linear.operating_point import Setup

@dataclass(frozen=True)
class LoopSpec:
    """Dynamics around the gain: controller, sample-and-hold delay, engine lag."""

    gains: Gains
    delay_s: float
    engine_lag_s: float
    pade_order: int = 4
    compensated_lag_s: float = 0.0  # the controller's lead (tau s + 1) / (r tau s + 1)
    lead_ratio: float = 1.0

    @classmethod
    def from_setup(cls, setup: Setup, engine_lag_s: float | None = None,
                   engine_delay_s: float | None = None, phase=None) -> LoopSpec:
        """The loop of a scenario: its engines' lag and dead time (``[engine_dynamics]``)
        unless given here; 0 is the paper's engines (thrust = command). In the vertical
        descent (``phase``) the loop runs at ``control.vd_natural_frequency_radps``, as it
        flies."""
        lag = setup.engine_lag_s if engine_lag_s is None else engine_lag_s
        dead = setup.engine_delay_s if engine_delay_s is None else engine_delay_s
        delay = 0.5 / setup.control.fsw_hz + 0.5 / setup.imu_rate_hz + dead
        # The flight software's lead: for the lag it was told, or (identifying it) for the
        # lag analysed here.
        comp = lag if setup.compensated_lag_s is None else setup.compensated_lag_s
        wn = (setup.control.vd_natural_frequency_radps
              if phase == Phase.VERTICAL_DESCENT else None)
        return cls(Gains.from_config(setup.control, wn), delay, lag,
                   compensated_lag_s=comp, lead_ratio=setup.control.lead_ratio)


def unit_loop(spec: LoopSpec) -> control.TransferFunction:
    """``A C P`` at unit gain [rad/rad]."""
    a, c, p = _blocks(spec)
    return a * c * p


def _blocks(spec: LoopSpec):
    """Actuator (delay, engine lag, the controller's lead), controller and plant."""
    g = spec.gains
    c = control.tf([g.kd, g.kp, g.ki], [1.0, 0.0])
    p = control.tf([1.0], [1.0, 0.0, 0.0])
    num, den = control.pade(spec.delay_s, spec.pade_order)
    a = control.tf(num, den)
    if spec.engine_lag_s > 0:
        a = a * control.tf([1.0], [spec.engine_lag_s, 1.0])
    if spec.compensated_lag_s > 0 and spec.lead_ratio < 1.0:
        tau = spec.compensated_lag_s
        a = a * control.tf([tau, 1.0], [spec.lead_ratio * tau, 1.0])
    return a, c, p


def disturbance_response(spec: LoopSpec) -> control.TransferFunction:
    """Closed loop from a disturbance angular acceleration at the plant input [rad/s^2] to
    the pointing angle [rad]: ``P / (1 + A C P)`` (unit allocation gain). A maneuver's own
    attitude excursion is its net moment / inertia through this."""
    a, c, p = _blocks(spec)
    return control.feedback(p, a * c)


def attitude_impulse_response(control_cfg, inertia_kgm2: float, dt_s: float, n_samples: int,
                              imu_rate_hz: float = 100.0) -> np.ndarray:
    """Pointing angle's response to a unit impulse of disturbance moment [rad / (N m s)],
    sampled at ``dt_s`` from 0 over ``n_samples``: the flight software's loop (its gains,
    the flight-software and IMU sample-and-hold delay, the paper's engines) with inertia
    ``inertia_kgm2``. The vehicle-objective maneuver design minimises what it drives."""
    from gnc.control import Gains

    spec = LoopSpec(Gains.from_config(control_cfg),
                    0.5 / control_cfg.fsw_hz + 0.5 / imu_rate_hz, 0.0)
    t = np.arange(int(n_samples)) * float(dt_s)
    return np.asarray(control.impulse_response(disturbance_response(spec), T=t).outputs,
                      float).ravel() / float(inertia_kgm2)


def loops(spec: LoopSpec, gain_2x2, inertia_ratio: float = 1.0):
    """Pitch and yaw loops, each broken at its actuator input with the other closed.

    ``L_i = e_ii h - e_ij e_ji h^2 / (1 + e_jj h)``, built in state space (the transfer
    function algebra of the coupled form is numerically hopeless at this order). Their
    integrator modes cancel only to rounding, so judge stability by
    :func:`closed_loop`, not by the poles of ``feedback(L_i, 1)``.
    """
    h = control.ss(unit_loop(spec)) * inertia_ratio
    e = np.asarray(gain_2x2, float)
    out = []
    for i, j in ((0, 1), (1, 0)):
        li = h * e[i, i]
        if abs(e[i, j] * e[j, i]) > 1e-9:
            li = li - (e[i, j] * e[j, i]) * (h * control.feedback(h, e[j, j]))
        out.append(li)
    return tuple(out)


def closed_loop(spec: LoopSpec, gain_2x2, inertia_ratio: float = 1.0):
    """Both axes closed at once: attitude commands (2) to attitudes (2).

    The two axes have the same dynamics ``h`` (Iyy = Izz), so ``diag(h) E = E diag(h)``
    and the allocation gain may sit anywhere in the loop.
    """
    h = control.ss(unit_loop(spec)) * inertia_ratio
    g = control.append(h, h) * control.ss([], [], [], np.asarray(gain_2x2, float))
    return control.feedback(g, np.eye(2))
