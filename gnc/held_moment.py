"""The pitch and yaw moment the attitude loop holds against the plant model's error.

After a failure the plant model is an estimate. An efficiency read a per cent off makes the
model's balanced thrust (the most the lit engines give with zero pitch and yaw moment,
:func:`gnc.feasibility.balanced_range`) a per cent off too, and at the gravity turn's ceiling
that per cent is the difference between the gate speed and a gate passed at 20 m/s (six
engines, one lost, LN-200: the model's ceiling 0.740 of full thrust, the engines' own
about 0.75). The attitude loop finds the error out: in a steady turn the moment it commands
is what the model needs to balance the real engines. Filtered, that moment is the balance
the ceiling's linear program asks for instead of zero (``FlightSoftware`` turns it on near
the ceiling only).

It learns on steps the model can be held to: in the gravity turn with every axis of the
allocation met (the moment then is the one delivered, in the model). It learns through a
maneuver too: the multisine's moments are periodic and zero-mean, and filtered over a
second they average out, while a maneuver flown again on a poor first estimate is where the
turn needs the balance most (six engines, engine 1 lost at 33.4 s, an LN-200: the first
estimate's balanced share 0.723 against 0.757 learned through the repeat). A new model or
lit set starts it again from zero (what it held was the old model's error).
"""

from __future__ import annotations

import math


class HeldMoment:
    """Filtered pitch and yaw moment command [N m].

    Parameters
    ----------
    time_constant_s : float
        Filter time constant [s]; 0 turns it off (:meth:`ready_for` stays False).
    """

    def __init__(self, time_constant_s: float):
        self.tau = float(time_constant_s)
        self.pitch_nm = 0.0
        self.yaw_nm = 0.0
        self._learned_s = 0.0  # time learned since the last restart [s]
        self._key = None  # what the model and the lit set were

    def ready_for(self, key) -> bool:
        """Learned for at least one time constant on the model and lit set ``key``
        stands for (see :meth:`update`)."""
        return key is self._key and self.tau > 0.0 and self._learned_s >= self.tau

    def update(self, key, pitch_nm: float, yaw_nm: float, dt_s: float, learn: bool) -> None:
        """Take one step's moment command. ``key`` stands for the model and the lit set it
        was allocated on (compared by identity): a new one restarts the filter at zero.
        ``learn``: the step is one to learn from (see the module docstring)."""
        if key is not self._key:
            self._key = key
            self.pitch_nm = self.yaw_nm = 0.0
            self._learned_s = 0.0
        if not learn or self.tau <= 0.0 or not (math.isfinite(pitch_nm)
                                                and math.isfinite(yaw_nm)):
            return
        f = min(dt_s / self.tau, 1.0)
        self.pitch_nm += f * (pitch_nm - self.pitch_nm)
        self.yaw_nm += f * (yaw_nm - self.yaw_nm)
        self._learned_s += dt_s
