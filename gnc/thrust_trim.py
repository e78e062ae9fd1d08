"""The gravity turn's thrust trim: the model's axial thrust scaled to what the accelerometer
reads.

The turn's predictor (:func:`gnc.guidance.predict_gate_miss`) flies the plant model's thrust.
A model a per cent or two off (an engine stuck early, its thrust in the biases, read on one
LN-200 window) makes it plan a turn that much short, and re-planning finds that out only as
the speed falls behind: the throttle creeps up for 25 s and the gate is passed fast (six
engines, engine 2 stuck at 11.3 s: the engines gave 0.982 of the model's axial force from
14 s to the gate, steadily, and the vehicle reached the gate at 12 m/s). The accelerometer
reads the axial specific force to a few parts in ten thousand. The ratio of what it read
over a step to what the model says the throttles flown over it give, filtered, scales the
model's thrust in the predictor; the command stays in the model's units, so the allocation
is unchanged. (Apollo's descent guidance flew on the measured acceleration for the same
reason.)

The trim learns only on steps the model can be held to: in the gravity turn, on a model the
flight software has changed since launch (``FlightSoftware`` holds the design model to be
the engines' own until a failure, so that a healthy flight flies as it always did; a
thrust-trimmed nominal turn moved six-engine flights with lagging engines onto other
outcomes at failures 20 s later), no maneuver flying (its throttles excite the engines'
lag), every axis of the allocation met, and the model and the lit set as they were when
the throttles were chosen. A new model or lit set starts it again from 1 (what it learned
was the old model's error).
"""

from __future__ import annotations

import math

# The trim stays within this share of the model's thrust: a larger gap is a failure for the
# detector, not a trim.
TRIM_LIMIT = 0.1
# Below this modelled axial acceleration [m/s^2] the ratio is not read (engines shut).
MIN_EXPECTED_MPS2 = 0.1


class TurnThrustTrim:
    """Filtered ratio of the measured to the modelled axial acceleration.

    Parameters
    ----------
    time_constant_s : float
        Filter time constant [s]; 0 turns the trim off (:attr:`scale` stays 1).
    """

    def __init__(self, time_constant_s: float):
        self.tau = float(time_constant_s)
        self.scale = 1.0
        self._dv = 0.0  # axial velocity increments since the last step [m/s]
        self._dt = 0.0  # their time [s]
        self._expected = None  # modelled axial acceleration of the throttles flown [m/s^2]
        self._key = None  # what the model and the lit set were when they were chosen

    def on_imu(self, dv_axial_mps: float, dt_s: float) -> None:
        """Take one IMU sample's velocity increment along body +x [m/s] over ``dt_s`` [s]."""
        self._dv += dv_axial_mps
        self._dt += dt_s

    def update(self, key) -> float:
        """Close the interval since the last step and return the scale for this one.

        ``key`` stands for the model and the lit set (compared by identity): a new one
        restarts the trim at 1."""
        if key is not self._key:
            self.scale = 1.0
        elif self._expected is not None and self._dt > 0.0 and self.tau > 0.0:
            ratio = (self._dv / self._dt) / self._expected
            if math.isfinite(ratio):
                s = self.scale + min(self._dt / self.tau, 1.0) * (ratio - self.scale)
                self.scale = min(max(s, 1.0 - TRIM_LIMIT), 1.0 + TRIM_LIMIT)
        self._key = key
        self._dv = self._dt = 0.0
        self._expected = None
        return self.scale

    def flown(self, expected_axial_mps2: float | None) -> None:
        """The modelled axial acceleration [m/s^2] of the throttles this step flies, or
        None where the step is not one to learn from (see the module docstring)."""
        if expected_axial_mps2 is not None and expected_axial_mps2 > MIN_EXPECTED_MPS2:
            self._expected = float(expected_axial_mps2)
