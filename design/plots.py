"""Plot of a multisine design: each input's throttle deviation over the maneuver."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def plot_design(d, path=None):
    """Stacked traces of every input, labelled with its RPF; saves PNG if ``path``."""
    n = len(d.inputs)
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.1 * n + 1), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(d.time_s, d.signals[i] * 100.0, lw=1.2)
        ax.set_ylabel(f"{i + 1}", rotation=0, labelpad=12)
        ax.text(1.01, 0.5, f"RPF {d.inputs[i].rpf:.3f}", transform=ax.transAxes, fontsize=8,
                va="center")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"multisine T = {d.T_s:g} s, peak {d.amp * 100:g} % throttle ({d.method})")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig
