"""Bode and step-response figures of an analysed operating point (returned, never shown)."""

from __future__ import annotations

import control
import numpy as np

from gnc.linear.loops import LoopSpec, closed_loop, loops
from gnc.linear.operating_point import Setup


def bode_figure(setup: Setup, result: dict, engine_lag_s=None):
    """Bode plot of both loops at the actuator input, titled with their margins.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    spec = LoopSpec.from_setup(setup, engine_lag_s)
    lp, ly = loops(spec, np.asarray(result["allocation_gain"]))
    w = np.logspace(-2, 2.5, 600)
    fig = plt.figure(figsize=(8, 6))
    control.bode_plot([lp, ly], w, label=["pitch", "yaw"], title="")
    text = "; ".join(f"{ax}: GM +{result[ax]['gain_margin_db']:.1f}/-"
                     f"{result[ax]['gain_reduction_margin_db']:.1f} dB, PM "
                     f"{result[ax]['phase_margin_deg']:.1f} deg at "
                     f"{result[ax]['gain_crossover_radps']:.2f} rad/s"
                     for ax in ("pitch", "yaw") if "phase_margin_deg" in result[ax])
    fig.suptitle(f"Loop at actuator input, t = {result['time_s']:g} s ({result['phase']}, "
                 f"model {result['model']})\n{text}", fontsize=8)
    return fig


def step_figure(setup: Setup, result: dict, engine_lag_s=None, ax=None):
    """Closed-loop (linear) step responses of both loops.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    spec = LoopSpec.from_setup(setup, engine_lag_s)
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 4))
    else:
        fig = ax.figure
    t = np.linspace(0, 10, 2001)
    cl = closed_loop(spec, np.asarray(result["allocation_gain"]))
    for k, name in enumerate(("pitch", "yaw")):
        resp = control.step_response(cl[k, k], t)
        ax.plot(resp.time, np.squeeze(resp.outputs), label=name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("attitude / command [-]")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Closed-loop step response (linear)")
    return fig
