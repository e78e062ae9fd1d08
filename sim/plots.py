"""Plots of runs. Library code draws on a given or new figure and saves; it never shows."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_trajectory(history: dict, path: str | Path | None = None, label: str = "",
                    axes=None, reference: dict | None = None):
    """The paper's Figures 2-3: altitude, speed, flight-path angle, pitch, thrust, throttles.

    Parameters
    ----------
    history : dict
        Time histories of a run (``RunResult.history``).
    path : path, optional
        Save the figure here as PNG.
    label : str
        Title.
    axes : array of 6 Axes, optional
        Draw into these instead of a new figure.
    reference : dict, optional
        A second history (e.g. the nominal flight) drawn dashed.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if axes is None:
        fig, axes = plt.subplots(3, 2, figsize=(11, 9), sharex=True)
    else:
        fig = np.ravel(axes)[0].figure
    ax = np.ravel(axes)
    t = history["time_s"]
    panels = [("altitude_m", "altitude above site [m]"), ("speed_mps", "planet-rel. speed [m/s]"),
              ("fpa_deg", "flight-path angle [deg]"), ("pitch_deg", "thrust-axis elevation [deg]")]
    for a, (key, ylabel) in zip(ax[:4], panels, strict=True):
        a.plot(t, history[key], lw=1.4)
        if reference is not None:
            a.plot(reference["time_s"], reference[key], "c--", lw=1.0, label="nominal")
        a.set_ylabel(ylabel)
        a.grid(alpha=0.3)
    ax[4].plot(t, np.asarray(history["thrust_n"]) / 1e3, lw=1.4, label="total")
    ax[4].set_ylabel("thrust [kN]")
    ax[4].grid(alpha=0.3)
    thr = np.asarray(history["throttle_cmd"])
    for j in range(thr.shape[1]):
        ax[5].plot(t, thr[:, j], lw=0.9, label=f"{j + 1}")
    ax[5].set_ylabel("throttle command [-]")
    ax[5].set_ylim(-0.05, 1.1)
    ax[5].legend(ncol=4, fontsize=7, title="engine", title_fontsize=7)
    ax[5].grid(alpha=0.3)
    for a in ax[4:]:
        a.set_xlabel("time [s]")
    if label:
        fig.suptitle(label)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig
