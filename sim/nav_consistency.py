"""Navigation-filter consistency: NEES and NIS over seeded open-loop descents.

A filter is consistent when its errors are as large as its covariance says: the normalised
estimation error squared ``e' P^-1 e`` (NEES) averaged over N runs is chi-square with
``N n`` degrees of freedom divided by N, and the same for the normalised innovation squared
(NIS) of the measurements (Bar-Shalom, Li and Kirubarajan, "Estimation with Applications
to Tracking and Navigation", 2001, Sec. 5.4). Here each run flies a powered descent with a
held thrust and a slow pitch oscillation (no control loop, so every run sees the same
trajectory shape), its own IMU and radar units and an initial estimate drawn from the
filter's prior, all from the run's child seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.stats import chi2

from gnc.eskf import N_ERR, ErrorStateKalmanFilter, InitialSigma
from gnc.fastmath import cross, dcm, from_rotvec, multiply
from sim.config import Scenario, imu_errors, load_scenario
from sim.dynamics import N_STATE, BodyParams, rk4_step
from sim.imu import Imu
from sim.navigation import filter_noise
from sim.radar import Radar, radar_model

ALTITUDE0_M = 1500.0
SPEED0_MPS = 80.0
FPA0_DEG = -50.0
TILT0_DEG = 30.0
THRUST_ACCEL_MPS2 = 4.5
PITCH_MOMENT_NM = 2.0e4
PITCH_PERIOD_S = 8.0


@dataclass(frozen=True)
class ConsistencyResult:
    """NEES and NIS of N runs at the altimeter sample times.

    Attributes
    ----------
    time_s : (T,) sample times [s]
    nees : (N, T) NEES of each run (16 degrees of freedom)
    nis : (N, T) NIS of each run's beams at each radar sample
    nis_dof : (N, T) number of beams behind each NIS value
    """

    time_s: np.ndarray
    nees: np.ndarray
    nis: np.ndarray
    nis_dof: np.ndarray

    def fraction_inside(self, which: str = "nees", level: float = 0.95) -> float:
        """Fraction of sample times where the run-average lies in its two-sided bounds."""
        n = self.nees.shape[0]
        if which == "nees":
            avg, dof = self.nees.sum(axis=0), np.full(self.nees.shape[1], n * N_ERR)
        else:
            avg, dof = self.nis.sum(axis=0), self.nis_dof.sum(axis=0)
        ok = dof > 0
        lo = chi2.ppf(0.5 * (1 - level), dof[ok])
        hi = chi2.ppf(0.5 * (1 + level), dof[ok])
        return float(np.mean((avg[ok] >= lo) & (avg[ok] <= hi)))

    def average(self, which: str = "nees") -> float:
        """Time-and-run average per degree of freedom (1 for a consistent filter)."""
        if which == "nees":
            return float(self.nees.mean() / N_ERR)
        return float(self.nis.sum() / self.nis_dof.sum())


def _initial_truth(scn: Scenario):
    pl = scn.planet
    site = pl.radius_m + scn.site.elevation_m
    up, east = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    tilt, fpa = math.radians(TILT0_DEG), math.radians(FPA0_DEG)
    r = (site + ALTITUDE0_M) * up
    omega = np.array([0.0, 0.0, pl.rotation_radps])
    v = SPEED0_MPS * (math.cos(fpa) * east + math.sin(fpa) * up) + np.cross(omega, r)
    bx = math.cos(tilt) * up - math.sin(tilt) * east
    by = np.array([0.0, 0.0, 1.0])
    bz = np.cross(bx, by)
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.column_stack([bx, by, bz])).as_quat()
    return r, v, q


def run_consistency(n_runs: int = 100, duration_s: float = 15.0, seed: int = 0,
                    overrides=("imu.preset=ln200", "imu.accel_scale_factor_ppm=0",
                               "imu.gyro_scale_factor_ppm=0"),
                    filter_noise_scale: float = 1.0, radar_noise_scale: float = 1.0,
                    progress: bool = False) -> ConsistencyResult:
    """Fly ``n_runs`` seeded descents and collect NEES and NIS.

    Parameters
    ----------
    overrides
        ``--set`` values of the scenario (IMU and radar figures). The default IMU has no
        scale-factor error: the filter models none (it has bias states only).
    filter_noise_scale, radar_noise_scale
        Multiply the filter's IMU noise densities and its radar noise figures (1 = the
        truth's): a filter told the wrong noise must fail the check.
    """
    from sim.run import planet_model

    scn = load_scenario(None, list(overrides))
    planet = planet_model(scn)
    veh = scn.vehicle
    params = BodyParams(scn.planet.mu_m3ps2, scn.planet.radius_m, scn.planet.j2,
                        tuple(np.asarray(veh.inertia_full_kgm2) / veh.mass_kg),
                        tuple(veh.imu_position_m), 0.0)
    e = imu_errors(scn.imu)
    base = filter_noise(scn)  # the closed loop's noise model, scaled if asked
    noise = replace(base, accel_noise_mps2_rthz=base.accel_noise_mps2_rthz * filter_noise_scale,
                    gyro_noise_radps_rthz=base.gyro_noise_radps_rthz * filter_noise_scale)
    model = radar_model(scn.radar)
    model = replace(model, altimeter_noise_fraction=model.altimeter_noise_fraction
                    * radar_noise_scale,
                    altimeter_noise_floor_m=model.altimeter_noise_floor_m * radar_noise_scale,
                    velocimeter_noise_fraction=model.velocimeter_noise_fraction
                    * radar_noise_scale,
                    velocimeter_noise_floor_mps=model.velocimeter_noise_floor_mps
                    * radar_noise_scale)
    nav = scn.navigation
    sigma = InitialSigma(nav.initial_position_sigma_m, nav.initial_velocity_sigma_mps,
                         math.radians(nav.initial_attitude_sigma_deg))
    dt = 1.0 / scn.sim.rate_hz
    n_steps = int(round(duration_s / dt))
    r0, v0, q0 = _initial_truth(scn)
    lever = np.asarray(veh.imu_position_m, float)
    mass = veh.mass_kg
    nees_all, nis_all, dof_all, times = [], [], [], None
    from tqdm import tqdm

    for child in tqdm(np.random.SeedSequence(seed).spawn(n_runs), desc="consistency runs",
                      unit="run", disable=not progress):
        imu_seed, radar_seed, init_seed = (int(c.generate_state(1)[0])
                                           for c in child.spawn(3))
        imu = Imu(e, seed=imu_seed)
        radar = Radar(replace(scn.radar, seed=radar_seed), planet.site_radius_m,
                      planet.omega_vec(), scn.sim.rate_hz)
        rng = np.random.default_rng(init_seed)
        dr = rng.normal(size=3) * sigma.position_m
        dv = rng.normal(size=3) * sigma.velocity_mps
        dth = rng.normal(size=3) * sigma.attitude_rad
        f = ErrorStateKalmanFilter(planet, lever, r0 - dr, v0 - dv,
                                   multiply(tuple(q0), from_rotvec(tuple(-dth))),
                                   np.zeros(3), noise, sigma, model, innovation_gate=1e9)
        s = np.zeros(N_STATE)
        s[0:3], s[3:6], s[6:10], s[13] = r0, v0, q0, mass
        nees, nis, dof, ts = [], [], [], []
        for k in range(n_steps):
            t = k * dt
            moment = (0.0, PITCH_MOMENT_NM * math.sin(2 * math.pi * t / PITCH_PERIOD_S), 0.0)
            s = rk4_step(s, dt, (THRUST_ACCEL_MPS2 * mass, 0.0, 0.0), moment, 0.0, params)
            dvm, dthm = imu.measure(s[14:17], s[17:20], dt)
            f.update(dvm, dthm, dt)
            samples = radar.samples(k + 1, t + dt, s)
            if not samples:
                continue
            f.nis_log.clear()
            for m in samples:
                f.on_radar(m)
            if samples[0].kind != "altimeter":
                continue
            c = np.array(dcm(tuple(s[6:10])))
            err = f.error_of(s[0:3] + c @ lever, s[3:6] + c @ cross(s[10:13], lever), s[6:10],
                             imu.accel_bias, imu.gyro_bias, radar.alt_bias)
            nees.append(float(err @ np.linalg.solve(f.P, err)))
            nis.append(sum(v for _, v, _ in f.nis_log))
            dof.append(sum(d for _, _, d in f.nis_log))
            ts.append(t + dt)
        nees_all.append(nees)
        nis_all.append(nis)
        dof_all.append(dof)
        times = ts
    return ConsistencyResult(np.array(times), np.array(nees_all), np.array(nis_all),
                             np.array(dof_all))


def main(argv=None) -> int:
    """``python -m sim.nav_consistency [--runs 100] [--seed 0] [--radar-noise-scale 1]``:
    print the NEES and NIS checks."""
    from gnc.cli import OneLineParser

    p = OneLineParser(prog="python -m sim.nav_consistency",
                      description="NEES / NIS consistency of the radar-aided navigation "
                                  "filter over seeded open-loop descents")
    p.add_argument("--runs", type=int, default=100, help="seeded runs (default 100)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration-s", type=float, default=15.0)
    p.add_argument("--radar-noise-scale", type=float, default=1.0,
                   help="the filter's radar noise figures times this (1 = the truth's)")
    p.add_argument("--imu-noise-scale", type=float, default=1.0,
                   help="the filter's IMU noise densities times this")
    a = p.parse_args(argv)
    if a.runs < 2 or not 1.0 <= a.duration_s <= 60.0 or a.radar_noise_scale <= 0 \
            or a.imu_noise_scale <= 0:
        p.error("need --runs >= 2, --duration-s in [1, 60] s and positive noise scales")
    r = run_consistency(a.runs, a.duration_s, a.seed, filter_noise_scale=a.imu_noise_scale,
                        radar_noise_scale=a.radar_noise_scale, progress=True)
    print(f"{a.runs} runs x {len(r.time_s)} altimeter samples, seed {a.seed}")
    for which in ("nees", "nis"):
        print(f"  {which.upper():4s} average per degree of freedom {r.average(which):.3f} "
              f"(1 if consistent); run-average inside its 95 % chi-square bounds at "
              f"{r.fraction_inside(which):.1%} of the samples")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
