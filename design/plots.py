"""Plot of a multisine design: each input's throttle deviation over the maneuver."""

from __future__ import annotations


def plot_design(d, axes=None):
    """Stacked traces of every input, labelled with its RPF.

    Parameters
    ----------
    d : MultisineDesign
    axes : sequence of n Axes, optional
        Draw into these instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    n = len(d.inputs)
    if axes is None:
        fig, axes = plt.subplots(n, 1, figsize=(8, 1.1 * n + 1), sharex=True)
    else:
        fig = axes[0].figure
    for i, ax in enumerate(axes):
        ax.plot(d.time_s, d.signals[i] * 100.0, lw=1.2)
        ax.set_ylabel(f"{i + 1}", rotation=0, labelpad=12)
        ax.text(1.01, 0.5, f"RPF {d.inputs[i].rpf:.3f}", transform=ax.transAxes, fontsize=8,
                va="center")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"multisine T = {d.T_s:g} s, peak {d.amp * 100:g} % throttle ({d.method})")
    fig.tight_layout()
    return fig
