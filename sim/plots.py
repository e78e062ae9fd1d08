"""Plots of runs and studies: ``(data, axes=None) -> Figure``. They draw and return; the
caller saves (:func:`save_figure`). No backend is chosen here (the CLIs choose Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np


def save_figure(fig, path: str | Path, dpi: int = 100) -> Path:
    """Save ``fig`` as PNG at ``path`` and close it; returns the path."""
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return Path(path)


def plot_trajectory(history: dict, label: str = "", axes=None,
                    reference: dict | None = None, detection_threshold: float | None = None):
    """The paper's Figures 2-3: altitude, speed, flight-path angle, pitch, thrust,
    throttles; and the failure detector's statistic against its threshold.

    Parameters
    ----------
    history : dict
        Time histories of a run (``RunResult.history``).
    label : str
        Title.
    axes : array of 8 Axes (4 x 2), optional
        Draw into these instead of a new figure.
    reference : dict, optional
        A second history (e.g. the nominal flight) drawn dashed.
    detection_threshold : float, optional
        The detector's threshold, drawn over its statistic.

    Returns
    -------
    matplotlib.figure.Figure
    """
    own = axes is None
    if own:
        fig, axes = plt.subplots(4, 2, figsize=(11, 11), sharex=True)
    else:
        fig = np.ravel(axes)[0].figure
    ax = np.ravel(axes)
    t = history["time_s"]
    panels = [("altitude_m", "altitude above site [m]"), ("speed_mps", "planet-rel. speed [m/s]"),
              ("fpa_deg", "flight-path angle [deg]"),
              ("thrust_elevation_deg", "thrust-axis elevation [deg]")]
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
    if len(ax) > 6:
        stat = np.asarray(history.get("detection_statistic", np.zeros(len(t))), float)
        ax[6].semilogy(t, np.maximum(stat, 1e-3), lw=1.0, label="CUSUM statistic")
        if detection_threshold is not None and np.isfinite(detection_threshold):
            ax[6].axhline(detection_threshold, color="r", ls="--", lw=1.0, label="threshold")
        ax[6].set_ylabel("failure detector [-]")
        ax[6].legend(fontsize=7)
        ax[6].grid(alpha=0.3, which="both")
        err = np.asarray(history.get("nav_position_error_m", np.zeros(len(t))), float)
        ax[7].plot(t, err, lw=1.0)
        ax[7].set_ylabel("navigation position error [m]")
        ax[7].grid(alpha=0.3)
    for a in ax[-2:]:
        a.set_xlabel("time [s]")
    if label:
        fig.suptitle(label)
    if own:
        # Margins fixed for this figure's 11 x 11 in grid: tight_layout measures every
        # text's extent, 0.65 s of a 4 s ``python -m sim run``.
        fig.subplots_adjust(left=0.075, right=0.985, bottom=0.05, top=0.955 if label else 0.985,
                            wspace=0.22, hspace=0.1)
    else:
        fig.tight_layout()
    return fig


def plot_imu_histograms(df, outcomes: dict):
    """Histograms of the IMU Monte Carlo's outcomes (``outcomes``: column -> label) over
    the cases that flew.

    Returns
    -------
    matplotlib.figure.Figure
    """
    OUTCOMES = outcomes
    ok = df[df["error"] == ""]
    groups = (list(ok.groupby("navigation", sort=False)) if "navigation" in ok
              else [("", ok)])
    fig, axes = plt.subplots(1, len(OUTCOMES), figsize=(4 * len(OUTCOMES), 3.4))
    for ax, (key, label) in zip(axes, OUTCOMES.items(), strict=True):
        allv = ok[key].astype(float)
        allv = allv[np.isfinite(allv)]
        bins = np.histogram_bin_edges(allv, bins=30) if len(allv) else 30
        for (nav, sub), color in zip(groups, ("tab:blue", "tab:orange", "tab:green"),
                                     strict=False):
            vals = sub[key].astype(float)
            ax.hist(vals[np.isfinite(vals)], bins=bins, color=color, alpha=0.6,
                    label=nav or None)
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("cases")
    if len(groups) > 1:
        axes[0].legend(title="navigation")
    fig.suptitle(f"IMU Monte Carlo: {len(ok)} cases flown, {int(ok.landed.sum())} landed")
    fig.tight_layout()
    return fig


def plot_fit_error(df):
    """Figure 4: box plots of fit error against maneuver length, one panel per amplitude.

    Returns
    -------
    matplotlib.figure.Figure
    """
    runs = df[~df.method.isin(["none", "nominal"]) & np.isfinite(df.fit_error.astype(float))]
    amps = sorted(runs.amp.unique(), reverse=True)
    methods = sorted(runs.method.unique())
    fig, axes = plt.subplots(1, max(len(amps), 1), figsize=(4.2 * max(len(amps), 1), 3.8),
                             sharey=True, squeeze=False)
    for ax, amp in zip(axes[0], amps, strict=False):
        sub = runs[runs.amp == amp]
        lengths = sorted(sub.T_s.unique())
        width = 0.8 / len(methods)
        for j, m in enumerate(methods):
            data = [sub[(sub.T_s == T) & (sub.method == m)].fit_error.values for T in lengths]
            pos = np.arange(len(lengths)) + (j - (len(methods) - 1) / 2) * width
            ax.boxplot(data, positions=pos, widths=width * 0.9, whis=(5, 95),
                       patch_artist=True, boxprops=dict(facecolor=f"C{j}", alpha=0.5),
                       medianprops=dict(color="red"), flierprops=dict(marker="+",
                                                                       markeredgecolor="red"))
            ax.plot([], [], "s", color=f"C{j}", alpha=0.5, label=m)
        ax.set_xticks(np.arange(len(lengths)), [f"{T:g}" for T in lengths])
        ax.set_xlabel("maneuver length [s]")
        ax.set_title(f"throttle amplitude {amp:g}")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("model fit error (Eq. 23)")
    axes[0][0].legend()
    fig.suptitle("Fit error vs maneuver (whiskers 5-95 %)")
    fig.tight_layout()
    return fig


CONDITIONS = [("vd_start_speed_mps", "gate speed [m/s]"),
              ("vd_start_fpa_deg", "gate flight-path angle [deg]"),
              ("vd_start_pitch_deg", "gate pitch off vertical [deg]"),
              ("touchdown_speed_mps", "TD speed [m/s]"),
              ("touchdown_fpa_deg", "TD flight-path angle [deg]"),
              ("touchdown_pitch_deg", "TD pitch off vertical [deg]")]


def plot_conditions(df, method: str):
    """Figure 5: gate and touchdown conditions vs length per amplitude, with references.

    Returns
    -------
    matplotlib.figure.Figure
    """
    runs = df[df.method == method]
    amps = sorted(runs.amp.unique(), reverse=True)
    nominal = df[df.method == "nominal"]
    none = df[df.method == "none"]
    fig, axes = plt.subplots(len(CONDITIONS), max(len(amps), 1),
                             figsize=(3.8 * max(len(amps), 1), 2.1 * len(CONDITIONS)),
                             sharex=True, squeeze=False)
    for c, amp in enumerate(amps):
        sub = runs[runs.amp == amp]
        lengths = sorted(sub.T_s.unique())
        for r, (key, label) in enumerate(CONDITIONS):
            ax = axes[r][c]
            data = [sub[sub.T_s == T][key].dropna().values for T in lengths]
            ax.boxplot(data, positions=np.arange(len(lengths)), whis=(5, 95),
                       medianprops=dict(color="red"), showfliers=False)
            if len(nominal):
                ax.axhline(float(nominal[key].iloc[0]), color="k", ls="--", lw=1,
                           label="nominal, no failure")
            if len(none) and np.isfinite(none[key].astype(float)).any():
                # Far off scale, the no-update reference would flatten the boxes: keep the
                # axes on the adapted runs and print its value instead.
                lim = ax.get_ylim()
                ref = float(none[key].median())
                ax.axhline(ref, color="tab:orange", ls=":", lw=1.5,
                           label="failure, no update (median)")
                ax.set_ylim(lim)
                if not lim[0] <= ref <= lim[1]:
                    ax.text(0.02, 0.9, f"no update: {ref:.3g}", transform=ax.transAxes,
                            fontsize=7, color="tab:orange")
            ax.set_xticks(np.arange(len(lengths)), [f"{T:g}" for T in lengths])
            ax.grid(alpha=0.3)
            if c == 0:
                ax.set_ylabel(label, fontsize=8)
            if r == 0:
                ax.set_title(f"amplitude {amp:g}")
            if r == len(CONDITIONS) - 1:
                ax.set_xlabel("maneuver length [s]")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"Gate and touchdown conditions ({method}; whiskers 5-95 %)")
    fig.tight_layout()
    return fig


def plot_failure_pair(none_history: dict, ours_history: dict, label: str):
    """Figure 6 form: one failure flown without adaptation (left) and with ours (right).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = plt.subplots(4, 4, figsize=(16, 11), sharex=True)
    for col, h in enumerate((none_history, ours_history)):
        plot_trajectory(h, axes=axes[:, 2 * col: 2 * col + 2], label=label)
    return fig


def plot_detection_roc(roc, default_threshold: float):
    """The detector's trade-off: share of nominal flights with a false alarm against the
    median delay of each failure kind, one curve per IMU preset, thresholds along the
    curves; the default threshold marked.

    Returns
    -------
    matplotlib.figure.Figure
    """
    kinds = [c.removesuffix("_delay_median_s") for c in roc.columns
             if c.endswith("_delay_median_s")]
    fig, axes = plt.subplots(1, len(kinds), figsize=(4.2 * len(kinds), 3.8), sharey=True,
                             squeeze=False)
    for ax, kind in zip(axes[0], kinds, strict=True):
        for j, (preset, g) in enumerate(roc.groupby("preset", sort=False)):
            d = g[f"{kind}_delay_median_s"].to_numpy(float)
            fa = g["false_alarm_share"].to_numpy(float)
            finite = np.isfinite(d)
            ax.plot(d[finite], fa[finite], "-o", ms=3, color=f"C{j}", label=preset)
            k = int(np.argmin(np.abs(np.log(g["threshold"].to_numpy(float))
                                     - np.log(default_threshold))))
            if np.isfinite(d[k]):
                ax.plot(d[k], fa[k], "k*", ms=10)
        ax.set_xscale("log")
        ax.set_xlabel(f"median delay, {kind.replace('_', ' ').replace('pct', '%')} [s]")
        ax.grid(alpha=0.3, which="both")
    axes[0][0].set_ylabel("nominal flights with a false alarm [-]")
    axes[0][0].legend(fontsize=8, title="IMU (star: default threshold)", title_fontsize=7)
    fig.suptitle("Residual detector: false alarms against delay over thresholds")
    fig.tight_layout()
    return fig


def plot_failure_time(df):
    """Outcome of the failure-time sweep: touchdown pitch against failure time per method
    and mode, landed runs filled, the others hollow.

    Returns
    -------
    matplotlib.figure.Figure
    """
    methods = list(dict.fromkeys(df.method))
    modes = list(dict.fromkeys(df["mode"]))
    fig, axes = plt.subplots(len(methods), len(modes), figsize=(4.2 * len(modes),
                             3.0 * len(methods)), sharex=True, sharey=True, squeeze=False)
    for r, m in enumerate(methods):
        for c, mode in enumerate(modes):
            ax = axes[r][c]
            sub = df[(df.method == m) & (df["mode"] == mode)]
            pitch = np.minimum(sub.touchdown_pitch_deg.astype(float).fillna(90.0), 90.0)
            ok = sub.landed.astype(bool)
            ax.scatter(sub.failure_time_s[ok], pitch[ok], s=10, color="tab:green",
                       label="landed")
            ax.scatter(sub.failure_time_s[~ok], pitch[~ok], s=14, facecolors="none",
                       edgecolors="tab:red", label="not landed")
            ax.set_yscale("symlog", linthresh=1.0)
            ax.set_title(f"{m}, {mode}: {int(ok.sum())}/{len(sub)} landed", fontsize=9)
            ax.grid(alpha=0.3)
            if r == len(methods) - 1:
                ax.set_xlabel("failure time [s]")
            if c == 0:
                ax.set_ylabel("touchdown pitch [deg]")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def plot_failure_pairs(df):
    """Outcome of every pair of engine failures: per method a matrix of first (rows)
    against second (columns) engine, green where it landed, red where not, a cross where
    the engines left cannot hover (losses) or no landing exists (a second engine stuck).

    Returns
    -------
    matplotlib.figure.Figure
    """
    methods = list(dict.fromkeys(df.method))
    engines = sorted(set(df["first"]) | set(df["second"]))
    pos = {e: k for k, e in enumerate(engines)}
    second = str(df["second_mode"].iloc[0]) if "second_mode" in df else "loss"
    fig, axes = plt.subplots(1, len(methods), figsize=(4.0 * len(methods), 3.8), squeeze=False)
    for ax, m in zip(axes[0], methods, strict=True):
        grid = np.full((len(engines), len(engines)), np.nan)
        for _, r in df[df.method == m].iterrows():
            grid[pos[r["first"]], pos[r["second"]]] = 1.0 if r["landed"] else 0.0
            if not r.get("six_can_hover", True) or r.get("landing_exists") is False:
                ax.plot(pos[r["second"]], pos[r["first"]], "kx")
        ax.imshow(grid, cmap="RdYlGn", vmin=0, vmax=1)
        ax.set_xticks(range(len(engines)), engines)
        ax.set_yticks(range(len(engines)), engines)
        ax.set_xlabel("second engine lost" if second == "loss" else f"second engine {second}")
        ax.set_ylabel("first engine lost")
        n = df[df.method == m]
        ax.set_title(f"{m}: {int(n.landed.sum())} / {len(n)} landed")
    fig.tight_layout()
    return fig
