"""Failure detection: the slot the flight software asks "has an engine failed?".

A :class:`Detector` sees every aligned IMU sample (the same Eqs. 15-17 samples the
adaptation uses) with the plant model the software flies on, and is polled once per
flight-software step; a :class:`Detection` starts the maneuver and the re-identification.
After a model update the software calls :meth:`Detector.rearm`, so that a later failure is
seen against the new model. PX4's allocator works the same way: it reacts to a failure
detector's status published by a separate module.

:class:`OracleDetector` is the paper's assumption: the failure time is announced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

__all__ = ["Detection", "Detector", "OracleDetector"]


@dataclass(frozen=True)
class Detection:
    """A detected failure.

    Attributes
    ----------
    time_s : float
        When it was detected, on the flight computer's clock [s].
    engine : int or None
        Suspected engine (1-based), None if the detector does not isolate.
    mode : str or None
        Suspected mode (``loss``, ``stuck``, ``partial``), None if unknown.
    statistic : float
        The test statistic at detection (NaN for the oracle).
    """

    time_s: float
    engine: int | None = None
    mode: str | None = None
    statistic: float = math.nan


class Detector(Protocol):
    """The contract of a failure detector."""

    def on_sample(self, sample, interval: int, plant, mass_kg: float) -> None:
        """Take one aligned IMU sample (``sysid.regressors.AlignedSample``) of IMU
        interval ``interval``, with the plant model flown and the mass estimate [kg]."""

    def poll(self, clock_s: float) -> Detection | None:
        """Once per flight-software step: a new detection, or None."""

    def rearm(self, plant) -> None:
        """The plant model was updated: test against it from now on."""


class OracleDetector:
    """The paper's oracle: each failure is announced at its onset time.

    Parameters
    ----------
    times_s : sequence of float
        Onset times [s] of the failures (the harness knows them; this is the oracle's
        nature, and why it is a baseline, not a detector).
    """

    def __init__(self, times_s=()):
        self._pending = sorted(float(t) for t in times_s)

    def on_sample(self, sample, interval: int, plant, mass_kg: float) -> None:
        return None

    def poll(self, clock_s: float) -> Detection | None:
        if self._pending and clock_s >= self._pending[0]:
            self._pending.pop(0)
            return Detection(clock_s)
        return None

    def rearm(self, plant) -> None:
        return None
