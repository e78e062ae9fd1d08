"""The maneuver's own attitude excursion in closed loop, per design objective.

    python -m sim.excursion [--amp 0.3] [--T 1.5] [--at-s 10] [--objectives rpf,vehicle]

Each objective's maneuver is flown as a check-out (``adaptation.checkout_at_s``) on a
healthy vehicle in the full simulation, and the same flight is flown without it; the
difference of the pointing errors (pitch, yaw) over the maneuver and a 3 s tail is the
excursion the maneuver itself drives. Prints a table and writes ``excursion.json`` and a
plot under ``--out``.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from design.multisine import RESPONSE_TAIL_S as TAIL_S  # the window the design minimises
from gnc.cli import OneLineParser


def pointing_errors(sets: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(time [s], (2, K) pitch and yaw pointing error [rad]) of one flight."""
    from sim.config import load_scenario
    from sim.run import Simulation

    h = Simulation(load_scenario(None, sets), history=True).run().history
    return np.asarray(h["time_s"]), np.asarray(h["pointing_error_rad"], float).T


def excursion(objective: str, amp: float, T_s: float, at_s: float,
              base: tuple | None = None) -> dict:
    """The maneuver's own peak pitch and yaw excursion [deg] (see the module docstring)."""
    common = [f"adaptation.maneuver_amp={amp}", f"adaptation.maneuver_T_s={T_s}",
              f"adaptation.objective={objective}"]
    t0, e0 = base if base is not None else pointing_errors(common)
    t1, e1 = pointing_errors(common + [f"adaptation.checkout_at_s={at_s}"])
    k = min(t0.size, t1.size)
    win = (t1[:k] >= at_s) & (t1[:k] <= at_s + T_s + TAIL_S)
    d = e1[:, :k] - e0[:, :k]
    peak = np.degrees(np.abs(d[:, win]).max(axis=1))
    return dict(objective=objective, amp=amp, T_s=T_s, at_s=at_s,
                pitch_excursion_deg=float(peak[0]), yaw_excursion_deg=float(peak[1]),
                time_s=t1[:k][win].tolist(), pitch_deg=np.degrees(d[0, win]).tolist(),
                yaw_deg=np.degrees(d[1, win]).tolist())


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="python -m sim.excursion", description=(
        "The maneuver's own closed-loop pitch/yaw excursion for each design objective."))
    p.add_argument("--amp", type=float, default=0.3, help="maneuver amplitude (default 0.3)")
    p.add_argument("--T", type=float, default=1.5, help="maneuver length [s] (default 1.5)")
    p.add_argument("--at-s", type=float, default=10.0,
                   help="check-out time in the gravity turn [s] (default 10)")
    p.add_argument("--objectives", default="rpf,vehicle",
                   help="design objectives, comma list (default rpf,vehicle)")
    p.add_argument("--out", type=Path, default=Path("out/excursion"), help="output directory")
    a = p.parse_args(argv)
    objectives = [w.strip() for w in a.objectives.split(",") if w.strip()]
    bad = [o for o in objectives if o not in ("rpf", "vehicle")]
    if bad or not objectives:
        print(f"error: --objectives {a.objectives!r}: each must be rpf or vehicle",
              file=sys.stderr)
        return 2
    if not (math.isfinite(a.at_s) and 0.0 <= a.at_s <= 40.0):
        print(f"error: --at-s {a.at_s}: must be in [0, 40] s (the gravity turn)",
              file=sys.stderr)
        return 2
    from sim.config import ConfigError, load_scenario

    try:  # the amplitude and length through the config's own checks
        load_scenario(None, [f"adaptation.maneuver_amp={a.amp}",
                             f"adaptation.maneuver_T_s={a.T}"])
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = []
    for obj in objectives:
        print(f"flying the {obj} maneuver (the vehicle objective designs for about a minute)",
              flush=True)
        rows.append(excursion(obj, a.amp, a.T, a.at_s))
    print(f"\nmaneuver's own excursion, amp {a.amp:g}, T {a.T:g} s, check-out at "
          f"{a.at_s:g} s (window + {TAIL_S:g} s):")
    print(f"  {'objective':<10s} {'pitch [deg]':>12s} {'yaw [deg]':>10s} {'max [deg]':>10s}")
    for r in rows:
        print(f"  {r['objective']:<10s} {r['pitch_excursion_deg']:12.4f} "
              f"{r['yaw_excursion_deg']:10.4f} "
              f"{max(r['pitch_excursion_deg'], r['yaw_excursion_deg']):10.4f}")
    if len(rows) == 2:
        m = [max(r["pitch_excursion_deg"], r["yaw_excursion_deg"]) for r in rows]
        print(f"  {rows[1]['objective']} vs {rows[0]['objective']}: "
              f"{100.0 * (1.0 - m[1] / m[0]):+.1f} % cut of the larger axis")
    a.out.mkdir(parents=True, exist_ok=True)
    path = a.out / "excursion.json"
    path.write_text(json.dumps(rows, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    for r in rows:
        for ax, key in zip(axes, ("pitch_deg", "yaw_deg"), strict=True):
            ax.plot(np.asarray(r["time_s"]) - a.at_s, r[key], label=r["objective"])
    axes[0].set_ylabel("pitch excursion [deg]")
    axes[1].set_ylabel("yaw excursion [deg]")
    axes[1].set_xlabel("time since the maneuver began [s]")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(a.out / "excursion.png", dpi=110)
    plt.close(fig)
    print(f"  table -> {path}\n  plot  -> {a.out / 'excursion.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
