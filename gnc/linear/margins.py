"""Stability margins, bandwidth and step metrics of SISO loops (python-control)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import control
import numpy as np


@dataclass(frozen=True)
class LoopMargins:
    """Margins of a loop broken at the actuator input.

    Attributes
    ----------
    gain_margin_db : float
        How much the loop gain may rise [dB] (inf: no upper phase crossover).
    gain_reduction_margin_db : float
        How much it may fall [dB] (the PID loop on a double integrator is conditionally
        stable; inf if no lower crossover).
    phase_margin_deg : float
    phase_crossover_radps, low_phase_crossover_radps : float
        Frequencies of the upper and lower gain margins [rad/s].
    gain_crossover_radps : float
    delay_margin_s : float
        Phase margin over gain crossover [s].
    stable : bool
        Closed-loop stability.
    """

    gain_margin_db: float
    gain_reduction_margin_db: float
    phase_margin_deg: float
    phase_crossover_radps: float
    low_phase_crossover_radps: float
    gain_crossover_radps: float
    delay_margin_s: float
    stable: bool

    def as_dict(self) -> dict:
        """Plain data (``margins.json``)."""
        return dataclasses.asdict(self)

    def __getitem__(self, key: str):  # read like the JSON it is written as
        return getattr(self, key)


def margins(loop, stable: bool | None = None) -> LoopMargins:
    """Margins of a loop broken at the actuator input.

    The PID loop around a double integrator is conditionally stable (its phase starts at
    -270 deg), so it has two gain margins: ``gain_margin_db``, how much the gain may rise,
    and ``gain_reduction_margin_db``, how much it may fall (both positive when stable).
    Also: phase margin [deg], crossovers [rad/s], delay margin [s] (phase margin over
    gain crossover), and closed-loop stability
    (``stable``, if given, else from the poles of ``feedback(loop, 1)``).
    """
    if stable is None:
        stable = bool(np.all(np.real(control.poles(control.feedback(loop, 1))) < 0))
    if isinstance(loop, control.TransferFunction):
        gms, pms, _, wpcs, wgcs, _ = control.stability_margins(loop, returnall=True)
    else:
        # State-space loops (the coupled ones) go through their frequency response: the
        # polynomial route overflows at their order.
        gms, pms, wpcs, wgcs = _crossings(loop)
    up = [(g, w) for g, w in zip(gms, wpcs, strict=True) if g > 1.0]
    down = [(g, w) for g, w in zip(gms, wpcs, strict=True) if 0.0 < g < 1.0]
    gm_up, w_up = min(up) if up else (math.inf, math.nan)
    gm_down, w_down = max(down) if down else (0.0, math.nan)
    if len(pms):
        k = int(np.argmin(np.abs(pms)))
        pm, wgc = float(pms[k]), float(wgcs[k])
    else:
        pm, wgc = math.inf, math.nan
    delay = math.radians(pm) / wgc if np.isfinite(pm) and wgc > 0 else math.inf
    return LoopMargins(
        gain_margin_db=20 * math.log10(gm_up) if np.isfinite(gm_up) else math.inf,
        gain_reduction_margin_db=-20 * math.log10(gm_down) if gm_down > 0 else math.inf,
        phase_margin_deg=pm, phase_crossover_radps=float(w_up),
        low_phase_crossover_radps=float(w_down), gain_crossover_radps=wgc,
        delay_margin_s=float(delay), stable=bool(stable))


def _refine(f, a: float, b: float, iters: int = 50) -> float:
    """Root of ``f`` between ``a`` and ``b`` (sign change), bisected in log frequency."""
    fa = f(a)
    for _ in range(iters):
        m = math.sqrt(a * b)
        fm = f(m)
        if (fm > 0) == (fa > 0):
            a, fa = m, fm
        else:
            b = m
    return math.sqrt(a * b)


def _crossings(loop, w_radps=None):
    """Gain margins, phase margins and their frequencies from the frequency response."""
    w = np.logspace(-3, 3, 3000) if w_radps is None else np.asarray(w_radps)
    resp = np.squeeze(loop.frequency_response(w).complex)

    def at(x):
        return complex(np.squeeze(loop(1j * x)))

    gms, wpcs, pms, wgcs = [], [], [], []
    im = resp.imag
    for k in np.nonzero(np.sign(im[:-1]) != np.sign(im[1:]))[0]:
        if resp.real[k] < 0:  # crossing the negative real axis: a phase crossover
            wc = _refine(lambda x: at(x).imag, w[k], w[k + 1])
            gms.append(-1.0 / at(wc).real)
            wpcs.append(wc)
    mag = np.log(np.abs(resp))
    for k in np.nonzero(np.sign(mag[:-1]) != np.sign(mag[1:]))[0]:
        wc = _refine(lambda x: math.log(abs(at(x))), w[k], w[k + 1])
        pms.append((math.degrees(np.angle(at(wc))) + 360.0) % 360.0 - 180.0)
        wgcs.append(wc)
    return np.array(gms), np.array(pms), np.array(wpcs), np.array(wgcs)


def bandwidth(closed, w_radps=None) -> float:
    """Lowest frequency [rad/s] where a closed loop's gain falls 3 dB below its DC gain."""
    w = np.logspace(-3, 3, 3000) if w_radps is None else np.asarray(w_radps)
    mag = np.abs(np.squeeze(closed.frequency_response(w).complex))
    below = np.nonzero(mag < mag[0] / math.sqrt(2.0))[0]
    if not below.size:
        return math.nan
    k = int(below[0])
    if k == 0:
        return float(w[0])
    # Interpolate the crossing in log-log.
    lm = np.log(mag[k - 1: k + 1])
    target = math.log(mag[0] / math.sqrt(2.0))
    f = (target - lm[0]) / (lm[1] - lm[0])
    return float(math.exp(math.log(w[k - 1]) + f * math.log(w[k] / w[k - 1])))


def step_metrics(closed, t_end_s: float = 15.0) -> dict:
    """Overshoot [%] and 2 % settling time [s] of a stable closed loop's step response."""
    if not np.all(np.real(control.poles(closed)) < 0):
        return dict(overshoot_pct=math.nan, settling_time_s=math.nan)
    info = control.step_info(closed, T=np.linspace(0, t_end_s, 3001),
                             SettlingTimeThreshold=0.02)
    return dict(overshoot_pct=float(info["Overshoot"]),
                settling_time_s=float(info["SettlingTime"]))
