"""Bode and step-response figures of an analysed operating point (saved, never shown)."""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np

from gnc.linear.loops import LoopSpec, closed_loop, loops
from gnc.linear.operating_point import Setup


def plot(setup: Setup, result: dict, out_dir: Path, engine_lag_s=None) -> list[Path]:
    """Bode (with margins) and step-response PNGs of both loops."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec = LoopSpec.from_setup(setup, engine_lag_s)
    lp, ly = loops(spec, np.asarray(result["allocation_gain"]))
    paths = []
    w = np.logspace(-2, 2.5, 600)
    plt.figure(figsize=(8, 6))
    control.bode_plot([lp, ly], w, label=["pitch", "yaw"], title="")
    text = "; ".join(f"{ax}: GM +{result[ax]['gain_margin_db']:.1f}/-"
                     f"{result[ax]['gain_reduction_margin_db']:.1f} dB, PM "
                     f"{result[ax]['phase_margin_deg']:.1f} deg at "
                     f"{result[ax]['gain_crossover_radps']:.2f} rad/s"
                     for ax in ("pitch", "yaw") if "phase_margin_deg" in result[ax])
    plt.suptitle(f"Loop at actuator input, t = {result['time_s']:g} s ({result['phase']}, "
                 f"model {result['model']})\n{text}", fontsize=8)
    paths.append(out_dir / "bode.png")
    plt.savefig(paths[-1], dpi=100)
    plt.close("all")
    fig, ax = plt.subplots(figsize=(7, 4))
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
    paths.append(out_dir / "step.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths
