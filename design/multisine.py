"""Orthogonal multi-sine maneuvers (paper Eq. 22) with peak-factor optimised phases.

Each input i gets its own harmonics of 1/T in the band, dealt out interleaved, so the
inputs are mutually orthogonal over [0, T] and have zero mean:
``u_i(t) = B_i sum_k A_ik sin(2 pi f_ik t + phi_ik)``. The phases (and optionally the
amplitudes) minimise the relative peak factor ``RPF = (max u - min u) / (2 sqrt(2) rms u)``
on the sample grid. Methods, one interface:

- ``casadi``: IPOPT through CasADi on the epigraph form ``min a - b, b <= u(t_k) <= a``,
  from ``starts`` seeded random starts, keeping the best; the NLP is built once per input
  and reused across starts;
- ``simplex``: the paper's route, SIDPAC ``mkmsswp``'s procedure (:func:`mkmsswp_phases`:
  Nelder-Mead restarted up to 50 times, the signal shifted in time to a zero crossing
  between restarts; seeds other than 0 start from random phases);
- ``schroeder``: Schroeder's phases, no optimisation.

``B_i`` scales every input to a peak deviation of ``amp`` (fraction of full thrust).

CLI: ``python -m design.multisine --T 1.5 --amp 0.05`` (see ``--help``).
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from design.simplex_search import simplex_search

METHODS = ("casadi", "simplex", "schroeder")
OBJECTIVES = ("rpf", "vehicle")


class DesignError(ValueError):
    """A design request that cannot be met (the message says why and what would work)."""


@dataclass(frozen=True)
class ManeuverSpec:
    """What a maneuver design is asked for: the key of a design wherever it is kept.

    Attributes
    ----------
    T_s : float, maneuver length [s]
    amp : float, peak throttle deviation [-]
    n_inputs : int, one input per engine
    method : {"casadi", "simplex", "schroeder"}
    objective : {"rpf", "vehicle"}
    starts : int, CasADi starts
    seed : int
    moment_arms : tuple of tuples or None
        (2, n) pitch and yaw moment per unit throttle [N m], for the ``vehicle``
        objective only (None otherwise, so that it does not split the key).
    attitude_response : tuple or None
        Closed-loop impulse response from disturbance moment to pointing angle on the
        design grid [rad / (N m s)] (``vehicle`` objective; see :func:`design`).
    """

    T_s: float
    amp: float
    n_inputs: int
    method: str = "casadi"
    objective: str = "rpf"
    starts: int = 10
    seed: int = 0
    moment_arms: tuple | None = None
    attitude_response: tuple | None = None

    def __post_init__(self):
        object.__setattr__(self, "T_s", float(self.T_s))
        object.__setattr__(self, "amp", float(self.amp))
        if self.objective != "vehicle":
            object.__setattr__(self, "moment_arms", None)
            object.__setattr__(self, "attitude_response", None)
        if self.moment_arms is not None:
            object.__setattr__(self, "moment_arms", tuple(
                tuple(float(x) for x in row) for row in np.asarray(self.moment_arms)))
        if self.attitude_response is not None:
            object.__setattr__(self, "attitude_response", tuple(
                float(x) for x in np.asarray(self.attitude_response).ravel()))

    def design(self) -> MultisineDesign:
        """Design it (seconds with CasADi at T = 1.5 s)."""
        arms = None if self.moment_arms is None else np.asarray(self.moment_arms)
        resp = None if self.attitude_response is None else np.asarray(self.attitude_response)
        return design(self.T_s, self.amp, n_inputs=self.n_inputs, method=self.method,
                      objective=self.objective, starts=self.starts, seed=self.seed,
                      moment_arms=arms, attitude_response=resp)

    def matches(self, d: MultisineDesign) -> bool:
        """Whether ``d`` is a design of this spec (length, amplitude, inputs, method,
        objective, seed)."""
        return (math.isclose(d.T_s, self.T_s) and math.isclose(d.amp, self.amp)
                and len(d.inputs) == self.n_inputs and d.method == self.method
                and d.objective == self.objective and d.seed == self.seed)

    def file_name(self) -> str:
        """A file name made of the spec's fields (a hash of the moment arms if any)."""
        name = (f"{self.method}_{self.objective}_T{self.T_s:g}_amp{self.amp:g}_n"
                f"{self.n_inputs}_s{self.starts}_v{self.seed}")
        if self.moment_arms is not None:
            import hashlib

            key = repr(self.moment_arms) + ("" if self.attitude_response is None
                                            else repr(self.attitude_response))
            name += "_" + hashlib.sha256(key.encode()).hexdigest()[:10]
        return name + ".json"


@dataclass(frozen=True)
class InputDesign:
    """One input's tones: frequencies [Hz], relative amplitudes, phases [rad], its RPF."""

    freqs_hz: np.ndarray
    amplitudes: np.ndarray
    phases_rad: np.ndarray
    rpf: float


@dataclass(frozen=True)
class MultisineDesign:
    """A complete maneuver: per-input designs and the sampled throttle deviations."""

    T_s: float
    fs_hz: float
    amp: float
    method: str
    objective: str
    seed: int
    time_s: np.ndarray
    inputs: tuple
    signals: np.ndarray  # (n_inputs, n_samples), throttle deviation [-]

    def to_json(self) -> dict:
        """The JSON form (keys fixed by the CLI contract)."""
        return dict(T_s=self.T_s, fs_hz=self.fs_hz, amp=self.amp, method=self.method,
                    objective=self.objective, seed=self.seed, time_s=self.time_s.tolist(),
                    inputs=[dict(freqs_hz=i.freqs_hz.tolist(), amplitudes=i.amplitudes.tolist(),
                                 phases_rad=i.phases_rad.tolist(), rpf=i.rpf)
                            for i in self.inputs],
                    signals=self.signals.tolist())

    def value(self, t_s: float) -> np.ndarray:
        """Throttle deviations (n_inputs,) at time ``t_s`` since the maneuver began."""
        if not 0.0 <= t_s < self.T_s:
            return np.zeros(len(self.inputs))
        return np.array([_signal(i, np.array([t_s]))[0] for i in self.inputs]) * self._scale

    @cached_property
    def _scale(self) -> np.ndarray:
        # Once per design: it samples every input over the whole period (0.6 ms, at each of
        # the maneuver's 75 flight-software steps before).
        return np.array([self.amp / max(np.abs(_signal(i, self.time_s)).max(), 1e-12)
                         for i in self.inputs])


def _signal(d: InputDesign, t: np.ndarray) -> np.ndarray:
    return (d.amplitudes[:, None] * np.sin(2 * np.pi * d.freqs_hz[:, None] * t[None, :]
                                           + d.phases_rad[:, None])).sum(axis=0)


def rpf(u: np.ndarray) -> float:
    """Relative peak factor ``(max u - min u) / (2 sqrt(2) rms u)`` (1 for a sine)."""
    u = np.asarray(u, float)
    return float((u.max() - u.min()) / (2.0 * math.sqrt(2.0) * math.sqrt(np.mean(u * u))))


def assign_frequencies(T_s: float, n_inputs: int, fmax_hz: float = 12.0,
                       fmin_hz: float | None = None) -> list[np.ndarray]:
    """Harmonics of 1/T in [fmin, fmax] dealt out interleaved to ``n_inputs`` inputs.

    Raises
    ------
    DesignError
        If an input would get no frequency; the message gives the smallest T that works.
    """
    fmin = 2.0 / T_s if fmin_hz is None else fmin_hz
    k = np.arange(math.ceil(fmin * T_s - 1e-9), math.floor(fmax_hz * T_s + 1e-9) + 1)
    k = k[k > 0]
    if k.size < n_inputs:
        # With fmin = 2/T the band holds floor(fmax T) - 1 harmonics.
        need = (n_inputs + 1) / fmax_hz if fmin_hz is None else \
            (n_inputs - 1) / max(fmax_hz - fmin_hz, 1e-9)
        raise DesignError(f"T = {T_s:g} s leaves {k.size} harmonics in [{fmin:g}, "
                          f"{fmax_hz:g}] Hz for {n_inputs} inputs: every input needs at "
                          f"least one; use T >= {need:.3g} s or widen the band")
    return [k[i::n_inputs] / T_s for i in range(n_inputs)]


MKMSSWP_LOOPS = 50  # SIDPAC's nloops
MKMSSWP_GOAL = 1.01  # SIDPAC's pfgoal
MKMSSWP_SHIFT_S = 1e-4  # time-shift resolution of the zero-crossing search [s]


def mkmsswp_phases(freqs_hz, amplitudes, T_s: float, dt_s: float, start=None,
                   power_share=None) -> np.ndarray:
    """Phases (sine convention, [rad]) of one input by SIDPAC ``mkmsswp``'s procedure.

    The paper's design route at its best, reproduced from Morelli's published procedure:
    Schroeder's phases for the given power spectrum as the start (or ``start``, in the
    cosine convention); then up to 50 rounds, while the relative peak factor is above 1.01,
    of a Nelder-Mead minimisation of the RPF (``fminsearch``'s tolerances: 1e-4 on phases
    and cost, 200 iterations per phase), each followed by a translation of the signal in
    time to its next zero crossing (every phase advanced by ``w tau``, tau in steps of
    1e-4 s), which restarts the simplex from a new point of the same signal family. The RPF
    is evaluated on ``t = 0:dt:T`` (both ends), as mkmsswp does. ``power_share`` (per tone)
    is what Schroeder's start integrates; mkmsswp gives every tone of every input
    ``1 / max(M)`` (M: tones per input), the default here is the input's own share.
    """
    f = np.asarray(freqs_hz, float)
    a = np.asarray(amplitudes, float)
    w = 2.0 * np.pi * f
    t = np.arange(int(round(T_s / dt_s)) + 1) * dt_s
    basis = w[:, None] * t[None, :]
    power = a * a / np.sum(a * a) if power_share is None else np.asarray(power_share, float)
    weight = np.sqrt(power)
    if start is None:
        ph = np.zeros(f.size)
        for n in range(1, f.size):  # Schroeder's Eq. 5, any frequencies and spectrum
            ph[n] = ph[n - 1] - 2.0 * np.pi * (f[n] - f[n - 1]) * T_s * power[:n].sum()
    else:
        ph = np.asarray(start, float).copy()

    def cost(p):
        # Tone by tone, as SIDPAC's pf_cost sums them: the restarts chain, and the same
        # arithmetic keeps the chain on the path SIDPAC's figures came from.
        # (numpy reduces axis 0 of a C-ordered array row after row: the same order)
        return rpf((weight[:, None] * np.cos(basis + p[:, None])).sum(axis=0))

    pf = cost(ph)
    n_shift = int(T_s / MKMSSWP_SHIFT_S) + 2
    # Offsets accumulated step by step (a running sum, as mkmsswp's loop adds them).
    offsets = np.cumsum(np.broadcast_to(MKMSSWP_SHIFT_S * w, (n_shift, f.size)), axis=0)
    for _ in range(MKMSSWP_LOOPS):
        if pf <= MKMSSWP_GOAL:
            break
        ph = simplex_search(cost, ph).x
        sign0 = np.sign(np.sum(weight * np.cos(ph)))
        signs = np.sign(np.sum(weight * np.cos(ph[None, :] + offsets), axis=1))
        crossed = np.flatnonzero(signs != sign0)
        if crossed.size:  # a zero-mean signal always crosses within one period
            ph = ph + offsets[crossed[0]]
        pf = cost(ph)
    # cos(x + ph) = sin(x + ph + pi/2)
    return np.mod(ph + 0.5 * np.pi, 2.0 * np.pi)


def schroeder_phases(n_tones: int) -> np.ndarray:
    """Schroeder's low-peak-factor phases for a flat spectrum."""
    k = np.arange(1, n_tones + 1)
    return -np.pi * k * (k - 1) / n_tones


class _CasadiRpf:
    """The epigraph NLP for one input's tone set, built once and reused across starts."""

    def __init__(self, freqs_hz, t, free_amplitudes: bool, min_share: float):
        import casadi as ca

        g = len(freqs_hz)
        self.g = g
        self.free = free_amplitudes and g > 1
        phi = ca.SX.sym("phi", g)
        amp = ca.SX.sym("A", g) if self.free else None
        a, b = ca.SX.sym("a"), ca.SX.sym("b")
        flat = math.sqrt(2.0 / g)  # unit rms
        amps = amp if self.free else ca.DM(np.full(g, flat))
        w = 2 * np.pi * np.asarray(freqs_hz)
        u = ca.vertcat(*[ca.dot(amps, ca.sin(w * tk + phi)) for tk in t])
        cons = [u - b, a - u]
        x = ca.vertcat(phi, *( [amp] if self.free else []), a, b)
        if self.free:
            cons.append(ca.sumsqr(amp) / 2.0 - 1.0)  # unit rms: RPF = (a - b) / (2 sqrt 2)
        gexpr = ca.vertcat(*cons)
        n_u = len(t)
        self.lbg = np.r_[np.zeros(2 * n_u), [0.0] if self.free else []]
        self.ubg = np.r_[np.full(2 * n_u, np.inf), [0.0] if self.free else []]
        lbx = np.r_[np.full(g, -np.inf), np.full(g, math.sqrt(min_share) * flat)
                    if self.free else [], -np.inf, -np.inf]
        self.lbx, self.ubx = lbx, np.full(len(lbx), np.inf)
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.max_iter": 300, "ipopt.tol": 1e-8}
        self.solver = ca.nlpsol("rpf", "ipopt", {"x": x, "f": a - b, "g": gexpr}, opts)
        self.flat = flat
        self.t = t
        self.w = w

    def run(self, phases0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        amps0 = np.full(self.g, self.flat)
        u0 = (amps0[:, None] * np.sin(self.w[:, None] * self.t[None, :] + phases0[:, None])).sum(0)
        x0 = np.r_[phases0, amps0 if self.free else [], u0.max(), u0.min()]
        sol = self.solver(x0=x0, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        x = np.asarray(sol["x"]).ravel()
        phases = np.mod(x[: self.g], 2 * np.pi)
        amps = x[self.g: 2 * self.g] if self.free else amps0
        return phases, amps


def net_moment_peaks(signals: np.ndarray, arms: np.ndarray) -> np.ndarray:
    """Peak |net moment| per axis of throttle deviations ``signals`` (n, K) through
    ``arms`` (2, n) [moment per unit throttle]: the maneuver's push on the vehicle."""
    return np.abs(np.asarray(arms, float) @ signals).max(axis=1)


def response_matrix(attitude_response: np.ndarray, n_samples: int, dt_s: float) -> np.ndarray:
    """(K_out, K) convolution matrix of an impulse response sampled at ``dt_s``: the
    response over ``K_out = len(attitude_response)`` samples to an input of ``n_samples``
    samples that is zero afterwards (the maneuver, then its tail)."""
    h = np.asarray(attitude_response, float)
    j = np.arange(h.size)[:, None] - np.arange(n_samples)[None, :]
    return np.where(j >= 0, h[np.clip(j, 0, None)], 0.0) * dt_s


def attitude_peaks(signals: np.ndarray, arms: np.ndarray, response_mat: np.ndarray
                   ) -> np.ndarray:
    """Peak |pointing excursion| per axis [rad] of throttle deviations ``signals`` (n, K)
    through ``arms`` (2, n) and the closed loop's :func:`response_matrix`."""
    return np.abs((np.asarray(arms, float) @ signals) @ response_mat.T).max(axis=1)


def _flat(freqs_hz, phases_rad) -> InputDesign:
    """An input with flat, unit-rms amplitudes (RPF not yet filled in)."""
    f = np.asarray(freqs_hz)
    return InputDesign(f, np.full(len(f), math.sqrt(2.0 / len(f))), phases_rad, 0.0)


class _CasadiVehicle:
    """All inputs' phases at once: minimise the peak net pitch and yaw moment (or, given the
    closed loop's ``response_mat``, the peak attitude excursion it drives), each input's
    RPF held under ``rpf_bound`` (epigraph form on the sample grid, unit-rms inputs)."""

    def __init__(self, freqs, t, arms, rpf_bound: float, response_mat=None):
        import casadi as ca

        self.freqs = [np.asarray(f) for f in freqs]
        n, k = len(freqs), len(t)
        self.sizes = [len(f) for f in freqs]
        phis = [ca.SX.sym(f"phi{i}", g) for i, g in enumerate(self.sizes)]
        a, b = ca.SX.sym("a", n), ca.SX.sym("b", n)
        m = ca.SX.sym("m")
        trow = ca.DM(np.asarray(t)[None, :])
        rows = []
        for f, phi in zip(self.freqs, phis, strict=True):
            g = len(f)
            w = ca.DM(2 * np.pi * f[:, None])
            rows.append(ca.DM(np.full((1, g), math.sqrt(2.0 / g)))
                        @ ca.sin(w @ trow + ca.repmat(phi, 1, k)))
        u = ca.vertcat(*rows)  # (n, K), unit rms
        scale = float(np.abs(arms).sum(axis=1).max())  # keeps the constraints O(1)
        self.response_mat = response_mat
        if response_mat is None:
            mom = ca.DM(np.asarray(arms, float)) @ u  # (2, K)
        else:
            # The excursion is linear in the moment, and each tone's response is fixed:
            # R sin(w t + phi) = (R sin w t) cos phi + (R cos w t) sin phi. So the filtered
            # moment is a sum over tones, not over samples (cheap to build and to solve).
            r = np.asarray(response_mat, float)
            tt = np.asarray(t)[None, :]
            filt = []
            for f, phi in zip(self.freqs, phis, strict=True):
                w = 2 * np.pi * np.asarray(f)[:, None]
                amp = math.sqrt(2.0 / len(f))
                sin_b, cos_b = r @ np.sin(w * tt).T, r @ np.cos(w * tt).T  # (K_out, g)
                filt.append(ca.DM(sin_b * amp) @ ca.cos(phi) + ca.DM(cos_b * amp) @ ca.sin(phi))
            a_arms = np.asarray(arms, float)
            mom = ca.vertcat(*[sum(float(a_arms[ax, i]) * filt[i].T for i in range(n))
                               for ax in range(2)])  # (2, K_out)
            scale *= float(np.abs(r).sum(axis=1).max())
        cons = [ca.vec(u - ca.repmat(b, 1, k)), ca.vec(ca.repmat(a, 1, k) - u),
                ca.vec(m - mom / scale), ca.vec(m + mom / scale),
                2 * math.sqrt(2) * rpf_bound - (a - b)]
        x = ca.vertcat(*phis, a, b, m)
        self.solver = ca.nlpsol("vehicle", "ipopt", {"x": x, "f": m, "g": ca.vertcat(*cons)},
                                {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                                 "ipopt.max_iter": 500, "ipopt.tol": 1e-8})
        self.n_g = int(ca.vertcat(*cons).shape[0])
        self.t, self.arms, self.scale = np.asarray(t), np.asarray(arms, float), scale

    def run(self, phases0: list[np.ndarray]) -> list[np.ndarray]:
        u = np.array([_signal(_flat(f, p), self.t)
                      for f, p in zip(self.freqs, phases0, strict=True)])
        m0 = (net_moment_peaks(u, self.arms) if self.response_mat is None else
              attitude_peaks(u, self.arms, self.response_mat)).max() / self.scale
        x0 = np.concatenate([*phases0, u.max(axis=1), u.min(axis=1), [m0]])
        sol = self.solver(x0=x0, lbg=np.zeros(self.n_g), ubg=np.full(self.n_g, np.inf))
        x = np.asarray(sol["x"]).ravel()
        out, at = [], 0
        for g in self.sizes:
            out.append(np.mod(x[at: at + g], 2 * np.pi))
            at += g
        return out


def _vehicle_phases(freqs, t, arms, rpf_bound, starts, rng, first, response_mat=None):
    """Best joint phases over ``starts`` (the first from the per-input design ``first``)."""
    nlp = _CasadiVehicle(freqs, t, arms, rpf_bound, response_mat)
    best = None
    for s in range(starts):
        p0 = first if s == 0 else [rng.uniform(0, 2 * np.pi, len(f)) for f in freqs]
        phases = nlp.run(p0)
        ins = [_flat(f, p) for f, p in zip(freqs, phases, strict=True)]
        sig = np.array([_signal(i, t) for i in ins])
        worst_rpf = max(rpf(u) for u in sig)
        sig /= np.abs(sig).max(axis=1, keepdims=True)
        peak = float((net_moment_peaks(sig, arms) if response_mat is None else
                      attitude_peaks(sig, arms, response_mat)).max())
        key = (worst_rpf > rpf_bound + 1e-6, peak)
        if best is None or key < best[0]:
            best = (key, phases)
    return best[1]


def design(T_s: float, amp: float, n_inputs: int = 8, fs_hz: float = 100.0,
           fmax_hz: float = 12.0, fmin_hz: float | None = None, starts: int = 10,
           seed: int = 0, method: str = "casadi", objective: str = "rpf",
           free_amplitudes: bool = False, min_share: float = 0.5,
           spectrum=None, moment_arms=None, rpf_bound: float = 1.45,
           attitude_response=None) -> MultisineDesign:
    """Design an orthogonal multi-sine maneuver.

    Parameters
    ----------
    T_s : float
        Maneuver length [s].
    amp : float
        Peak throttle deviation per input, fraction of full thrust (0.05 = 5 %).
    n_inputs : int
        Number of inputs (one per engine).
    fs_hz : float
        Sample rate of the grid the peak factor is evaluated on [Hz].
    fmax_hz, fmin_hz : float
        Band; default fmin is 2/T (as mkmsswp).
    starts : int
        Random starts of the CasADi method.
    seed : int
        Seeds the random starts (CasADi); for ``simplex``, seed 0 starts from Schroeder's
        phases and any other seed from random phases (a different local minimum).
    method : {"casadi", "simplex", "schroeder"}
    objective : {"rpf", "vehicle"}
        ``rpf``: each input's own peak factor. ``vehicle`` (CasADi only): all phases
        jointly, minimising the peak pitch and yaw attitude excursion the maneuver drives
        through the closed loop (``attitude_response``), with every input's RPF held under
        ``rpf_bound``; starts from the ``rpf`` design. Without ``attitude_response``, the
        peak net moment itself (which the attitude does not follow: the loop filters it).
    free_amplitudes : bool
        Also optimise each input's tone amplitudes (CasADi only), each tone keeping at
        least ``min_share`` of the flat power.
    spectrum : sequence of float, optional
        Relative amplitude of each harmonic of the band (default flat).
    moment_arms : (2, n_inputs) array, optional
        Pitch and yaw moment per unit throttle of each input [N m] (``vehicle`` objective,
        required there; the CLI reads them from a vehicle TOML).
    rpf_bound : float
        Per-input RPF bound of the ``vehicle`` objective.
    attitude_response : (K_out,) array, optional
        Closed-loop impulse response from a disturbance moment to the pointing angle,
        sampled at ``1 / fs_hz`` from the maneuver's start over the maneuver and its tail
        [rad / (N m s)] (``vehicle`` objective; the harness builds it from the flight
        software's gains and inertia, ``gnc.linear.loops.disturbance_response``).
    """
    if method not in METHODS:
        raise DesignError(f"method = {method!r}: must be one of {', '.join(METHODS)}")
    if objective not in OBJECTIVES:
        raise DesignError(f"objective = {objective!r}: must be one of {', '.join(OBJECTIVES)}")
    _check_numbers(T_s=T_s, amp=amp, fs_hz=fs_hz, fmax_hz=fmax_hz, starts=starts,
                   n_inputs=n_inputs, fmin_hz=fmin_hz)
    freqs = assign_frequencies(T_s, n_inputs, fmax_hz, fmin_hz)
    t = np.arange(int(round(T_s * fs_hz))) / fs_hz
    rng = np.random.default_rng(seed)
    all_k = np.sort(np.concatenate(freqs))
    rel = None if spectrum is None else np.asarray(spectrum, float)
    if rel is not None and rel.size != all_k.size:
        raise DesignError(f"spectrum has {rel.size} values; the band holds {all_k.size} "
                          "harmonics")
    inputs = []
    for f in freqs:
        g = len(f)
        if rel is None:
            base = np.full(g, math.sqrt(2.0 / g))
        else:
            r = rel[np.searchsorted(all_k, f)]
            base = r / np.sqrt(np.sum(r ** 2) / 2)
        ph0 = schroeder_phases(g)
        if method == "schroeder" or g == 1:
            phases, amps = ph0, base
        elif method == "simplex":
            # seed 0 starts from Schroeder's phases (mkmsswp); other seeds from random
            # phases, which gives the paper's "versions" (local minima of the same method).
            p0 = None if seed == 0 else rng.uniform(0, 2 * np.pi, g)
            share = None if rel is not None else np.full(g, 1.0 / max(map(len, freqs)))
            phases = mkmsswp_phases(np.asarray(f), base, T_s, 1.0 / fs_hz, p0, share)
            amps = base
        else:
            nlp = _CasadiRpf(f, t, free_amplitudes, min_share)
            best = None
            for s in range(starts):
                p0 = ph0 if s == 0 else rng.uniform(0, 2 * np.pi, g)
                ph, am = nlp.run(p0)
                if not free_amplitudes:
                    am = base
                val = rpf(_signal(InputDesign(f, am, ph, 0.0), t))
                if best is None or val < best[0] - 1e-12:
                    best = (val, ph, am)
            _, phases, amps = best
        d = InputDesign(np.asarray(f), np.asarray(amps), np.asarray(phases), 0.0)
        inputs.append(InputDesign(d.freqs_hz, d.amplitudes, d.phases_rad, rpf(_signal(d, t))))
    if objective == "vehicle":
        if method != "casadi":
            raise DesignError("objective = 'vehicle' needs method = 'casadi'")
        if moment_arms is None:
            raise DesignError("objective = 'vehicle' needs moment_arms, the (2, n) pitch and "
                              "yaw moment per unit throttle of each input [N m]")
        arms = np.asarray(moment_arms, float)
        if arms.shape != (2, n_inputs):
            raise DesignError(f"moment_arms must have shape (2, {n_inputs}), got {arms.shape}")
        first = [i.phases_rad for i in inputs]
        mat = None
        if attitude_response is not None:
            resp = np.asarray(attitude_response, float).ravel()
            if resp.size < t.size or not np.isfinite(resp).all():
                raise DesignError(f"attitude_response has {resp.size} samples: needs at least "
                                  f"the maneuver's {t.size}, all finite")
            mat = response_matrix(resp, t.size, 1.0 / fs_hz)
        phases = _vehicle_phases(freqs, t, arms, rpf_bound, starts, rng, first, mat)
        inputs = []
        for f, p in zip(freqs, phases, strict=True):
            d = _flat(f, p)
            inputs.append(InputDesign(d.freqs_hz, d.amplitudes, p, rpf(_signal(d, t))))
    sig = np.array([_signal(i, t) for i in inputs])
    sig *= amp / np.abs(sig).max(axis=1, keepdims=True)
    return MultisineDesign(float(T_s), float(fs_hz), float(amp), method, objective, int(seed),
                           t, tuple(inputs), sig)


def _check_numbers(T_s, amp, fs_hz, fmax_hz, starts, n_inputs, fmin_hz=None) -> None:
    """One-line errors naming the argument (the CLI flag in brackets)."""
    def need(ok, name, flag, value, what):
        if not ok:
            raise DesignError(f"{name} [{flag}] = {value!r}: {what}")

    for name, flag, v in (("T_s", "--T", T_s), ("amp", "--amp", amp), ("fs_hz", "--fs", fs_hz),
                          ("fmax_hz", "--fmax", fmax_hz)):
        need(isinstance(v, (int, float)) and math.isfinite(v) and v > 0, name, flag, v,
             "must be a finite number > 0")
    need(amp <= 1.0, "amp", "--amp", amp, "must be <= 1 (a fraction of full thrust)")
    need(fs_hz > 2 * fmax_hz, "fs_hz", "--fs", fs_hz,
         f"must be > 2 fmax = {2 * fmax_hz:g} Hz (Nyquist)")
    need(int(starts) == starts and starts >= 1, "starts", "--starts", starts,
         "must be a whole number >= 1")
    need(int(n_inputs) == n_inputs and n_inputs >= 1, "n_inputs", "--inputs", n_inputs,
         "must be a whole number >= 1")
    if fmin_hz is not None:
        need(math.isfinite(fmin_hz) and 0 <= fmin_hz < fmax_hz, "fmin_hz", "--fmin", fmin_hz,
             f"must be finite and in [0, fmax = {fmax_hz:g}) Hz")


def _cli_vehicle_moment_arms(vehicle=None) -> np.ndarray:
    """(2, n) pitch and yaw moment per unit throttle [N m] of a vehicle config (default:
    the shipped reference vehicle). The CLI's only: the library takes arrays."""
    from gnc.config import VehicleConfig
    from gnc.vehicle import PlantModel, engine_geometry

    v = VehicleConfig() if vehicle is None else vehicle
    geom = engine_geometry(v)
    return PlantModel.nominal(geom.n).effectiveness(geom)[1:3]


# The vehicle objective minimises the excursion over the maneuver and this tail after it.
RESPONSE_TAIL_S = 3.0


def _cli_attitude_response(vehicle, control_cfg, T_s: float, fs_hz: float) -> np.ndarray:
    """The flight software's closed-loop attitude impulse response for the CLI (pitch
    inertia at full mass, the scenario's [control]); the library takes arrays."""
    from gnc.linear.loops import attitude_impulse_response

    n = int(round((T_s + RESPONSE_TAIL_S) * fs_hz))
    return attitude_impulse_response(control_cfg, vehicle.inertia_full_kgm2[1], 1.0 / fs_hz, n)


def check_design(d: MultisineDesign, rtol: float = 1e-9) -> None:
    """Refuse a design whose sampled signals are not what its tones give (an edited or
    corrupt file), or whose numbers are not finite.

    Raises
    ------
    DesignError
    """
    if not (math.isfinite(d.T_s) and d.T_s > 0 and math.isfinite(d.amp) and d.amp > 0
            and math.isfinite(d.fs_hz) and d.fs_hz > 0):
        raise DesignError(f"design has T_s={d.T_s}, amp={d.amp}, fs_hz={d.fs_hz}: each must "
                          "be finite and > 0")
    if d.signals.shape != (len(d.inputs), d.time_s.size) or not np.isfinite(d.signals).all():
        raise DesignError(f"design signals have shape {d.signals.shape} or non-finite values")
    sig = np.array([_signal(i, d.time_s) for i in d.inputs])
    sig *= d.amp / np.abs(sig).max(axis=1, keepdims=True)
    if not np.allclose(sig, d.signals, rtol=rtol, atol=rtol * d.amp):
        raise DesignError("design signals differ from what its tones give (edited?)")


def from_json(data: dict) -> MultisineDesign:
    """Rebuild a design from its JSON form."""
    inputs = tuple(InputDesign(np.asarray(i["freqs_hz"]), np.asarray(i["amplitudes"]),
                               np.asarray(i["phases_rad"]), i["rpf"]) for i in data["inputs"])
    return MultisineDesign(data["T_s"], data["fs_hz"], data["amp"], data["method"],
                           data["objective"], data["seed"], np.asarray(data["time_s"]),
                           inputs, np.asarray(data["signals"]))


def _parse_fmin(text: str, T_s: float) -> float | None:
    if text.replace(" ", "").upper() == "2/T":
        return None  # the default band bottom, relative to T
    if "/" in text:
        num, den = text.split("/", 1)
        if den.strip().upper() == "T":
            return float(num) / T_s
    return float(text)


def main(argv: list[str] | None = None) -> int:
    from gnc.cli import OneLineParser  # the CLI only; the library needs nothing of gnc

    p = OneLineParser(prog="python -m design.multisine", description=(
        "Design orthogonal multi-sine maneuvers with peak-factor optimised phases."))
    p.add_argument("--T", type=float, required=True, help="maneuver length [s]")
    p.add_argument("--amp", type=float, required=True,
                   help="peak throttle deviation, fraction of full thrust (0.05 = 5 %%)")
    p.add_argument("--inputs", type=int, default=8, help="number of inputs (default 8)")
    p.add_argument("--fs", type=float, default=100.0, help="sample rate [Hz] (default 100)")
    p.add_argument("--fmax", type=float, default=12.0, help="band top [Hz] (default 12)")
    p.add_argument("--fmin", default="2/T", help="band bottom [Hz] or k/T (default 2/T)")
    p.add_argument("--starts", type=int, default=10, help="CasADi random starts (default 10)")
    p.add_argument("--seed", type=int, default=0, help="seed of the starts (default 0)")
    p.add_argument("--method", choices=METHODS, default="casadi")
    p.add_argument("--objective", choices=OBJECTIVES, default="rpf",
                   help="rpf: each input's peak factor; vehicle: all inputs jointly, "
                        "minimising the peak pitch and yaw attitude excursion through the "
                        "closed loop (CasADi)")
    p.add_argument("--rpf-bound", type=float, default=1.45,
                   help="per-input RPF bound of the vehicle objective (default 1.45)")
    p.add_argument("--vehicle", type=Path, default=None,
                   help="scenario TOML whose [vehicle] and [control] give the engine moment "
                        "arms and the closed loop (default: the shipped vehicle)")
    p.add_argument("--free-amplitudes", action="store_true",
                   help="also shape each input's tone amplitudes (CasADi)")
    p.add_argument("--out", type=Path, help="write the design as JSON here")
    p.add_argument("--plot", type=Path, help="write a PNG of the signals here")
    a = p.parse_args(argv)
    try:
        for flag, path in (("--out", a.out), ("--plot", a.plot)):
            if path is not None and path.is_dir():
                raise DesignError(f"{flag} {path}: is a directory; give a file name")
        arms = resp = None
        if a.objective == "vehicle":
            from gnc.config import ConfigError, ControlConfig, VehicleConfig, build, read_toml

            try:
                data = read_toml(a.vehicle) if a.vehicle else {}
                veh = build(VehicleConfig, data.get("vehicle", {}), "vehicle")
                ctl = build(ControlConfig, data.get("control", {}), "control")
            except ConfigError as exc:
                raise DesignError(str(exc)) from None
            arms = _cli_vehicle_moment_arms(veh)
            resp = _cli_attitude_response(veh, ctl, a.T, a.fs)
        _check_numbers(a.T, a.amp, a.fs, a.fmax, a.starts, a.inputs)
        try:
            fmin = _parse_fmin(a.fmin, a.T)
        except ValueError:
            raise DesignError(f"fmin_hz [--fmin] = {a.fmin!r}: expected a number [Hz] or "
                              "k/T") from None
        d = design(a.T, a.amp, a.inputs, a.fs, a.fmax, fmin, a.starts,
                   a.seed, a.method, a.objective, a.free_amplitudes, moment_arms=arms,
                   rpf_bound=a.rpf_bound, attitude_response=resp)
    except (DesignError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"multisine T = {d.T_s:g} s, amp = {d.amp:g}, method = {d.method}, seed = {d.seed}")
    print(f"  {'input':>5s}  {'frequencies [Hz]':<34s} {'RPF':>6s}")
    for i, inp in enumerate(d.inputs):
        fr = ", ".join(f"{f:.3g}" for f in inp.freqs_hz)
        print(f"  {i + 1:>5d}  {fr:<34s} {inp.rpf:6.3f}")
    print(f"  worst RPF {max(i.rpf for i in d.inputs):.3f}")
    if a.objective == "vehicle":
        peaks = net_moment_peaks(d.signals, arms) / 1e3
        print(f"  peak net moment at amp {d.amp:g}: pitch {peaks[0]:.1f} kN m, yaw "
              f"{peaks[1]:.1f} kN m")
        att = np.degrees(attitude_peaks(d.signals, arms,
                                        response_matrix(resp, d.signals.shape[1], 1 / d.fs_hz)))
        print(f"  peak attitude excursion through the closed loop (linear): pitch "
              f"{att[0]:.3f} deg, yaw {att[1]:.3f} deg")
    if a.out:
        try:
            a.out.parent.mkdir(parents=True, exist_ok=True)
            tmp = a.out.with_name(f".{a.out.name}.tmp")
            tmp.write_text(json.dumps(d.to_json(), allow_nan=False))
            tmp.replace(a.out)
        except OSError as exc:
            print(f"error: --out {a.out}: cannot write ({exc.strerror or exc})",
                  file=sys.stderr)
            return 2
        print(f"  design -> {a.out}")
    if a.plot:
        import matplotlib

        matplotlib.use("Agg")  # the CLI's choice; the library never picks a backend
        import matplotlib.pyplot as plt

        from design.plots import plot_design

        fig = plot_design(d)
        fig.savefig(a.plot, dpi=110)
        plt.close(fig)
        print(f"  plot   -> {a.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
