"""The maneuver the lander carries: designed before the flight by the harness.

The flight software never designs its maneuver (``gnc`` imports neither ``design`` nor
``sim``); the harness turns the scenario's ``[adaptation]`` into a
:class:`design.multisine.ManeuverSpec`, designs it with ``design/`` (once per process and
spec) or takes it from a :class:`DesignStore`, and hands it to the flight software. A
single flight hands over a :class:`DeferredManeuver`, the same design made when the flight
first flies it (a flight that never does pays nothing for it).
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

from design.multisine import (
    RESPONSE_TAIL_S,
    DesignError,
    ManeuverSpec,
    MultisineDesign,
    check_design,
    from_json,
)
from gnc.vehicle import PlantModel, engine_geometry

__all__ = ["DeferredManeuver", "DesignStore", "ManeuverSpec", "StoreError", "carried_maneuver",
           "maneuver_for", "spec_for"]


class StoreError(ValueError):
    """A kept design that cannot be used (the message names the file and what to do)."""


DESIGN_FS_HZ = 100.0  # design.multisine's default grid


def spec_for(scn) -> ManeuverSpec:
    """The maneuver spec of a scenario's ``[adaptation]`` and vehicle. The ``vehicle``
    objective takes the moment arms and the flight software's closed-loop attitude response
    (``gnc.linear.loops.attitude_impulse_response``, pitch inertia at full mass)."""
    ad = scn.adaptation
    geom = engine_geometry(scn.vehicle)
    arms = resp = None
    if ad.objective == "vehicle":
        from gnc.linear.loops import attitude_impulse_response

        arms = PlantModel.nominal(geom.n).effectiveness(geom)[1:3]
        n = int(round((ad.maneuver_T_s + RESPONSE_TAIL_S) * DESIGN_FS_HZ))  # + the tail
        resp = attitude_impulse_response(scn.control, scn.vehicle.inertia_full_kgm2[1],
                                         1.0 / DESIGN_FS_HZ, n, scn.sim.rate_hz)
    return ManeuverSpec(ad.maneuver_T_s, ad.maneuver_amp, geom.n, ad.method, ad.objective,
                        ad.starts, ad.seed, arms, resp)


@functools.lru_cache(maxsize=64)
def _designed(spec: ManeuverSpec) -> MultisineDesign:
    return spec.design()


def maneuver_for(scn) -> MultisineDesign | None:
    """The scenario's maneuver (None without adaptation), designed once per process and
    spec: a compare of 120 runs designs each of its few maneuvers once."""
    if not scn.adaptation.enabled:
        return None
    return _designed(spec_for(scn))


class DeferredManeuver:
    """The scenario's maneuver, designed when the flight first flies it.

    A flight that never flies a maneuver (no failure, no check-out) never pays for the
    design (the CasADi multistart: about 1.7 s of a 6 s ``python -m sim run``). The design
    is the one :func:`maneuver_for` gives (the same process-wide cache), so a flight that
    does fly it flies the same numbers. Satisfies ``gnc.adaptation.Maneuver``.

    Parameters
    ----------
    spec : ManeuverSpec
    """

    def __init__(self, spec: ManeuverSpec):
        self.spec = spec
        self.T_s = spec.T_s
        self.amp = spec.amp
        self._design: MultisineDesign | None = None

    @property
    def designed(self) -> bool:
        """Whether the design has been made (the flight asked for the maneuver)."""
        return self._design is not None

    def value(self, t_s: float):
        """Throttle deviations (n,) at ``t_s`` since the maneuver began."""
        if self._design is None:
            self._design = _designed(self.spec)
        return self._design.value(t_s)


def carried_maneuver(scn) -> DeferredManeuver | None:
    """What a flight of ``scn`` carries when it is handed no design: the scenario's
    maneuver, designed on first use (None without adaptation)."""
    if not scn.adaptation.enabled:
        return None
    return DeferredManeuver(spec_for(scn))


class DesignStore:
    """Designs on disk, one JSON file per spec (``design.multisine`` JSON form), named by
    the spec's fields. A file whose contents are not the design of its spec (edited,
    corrupt, or another design) is refused.

    Parameters
    ----------
    folder : path
    """

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)

    def path(self, spec: ManeuverSpec) -> Path:
        return self.folder / spec.file_name()

    def get(self, spec: ManeuverSpec) -> MultisineDesign | None:
        """The kept design of ``spec``, None if there is none.

        Raises
        ------
        StoreError
            If the file is not a valid design, or not the design of ``spec``.
        """
        path = self.path(spec)
        if not path.exists():
            return None
        try:
            d = from_json(json.loads(path.read_text()))
            check_design(d)
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError,
                DesignError) as exc:
            raise StoreError(f"{path}: not a valid design file ({type(exc).__name__}: "
                             f"{exc}); delete it to have it designed again") from None
        if not spec.matches(d):
            raise StoreError(f"{path}: holds the design of T={d.T_s:g} s, amp={d.amp:g}, "
                             f"{len(d.inputs)} inputs, {d.method}/{d.objective}, seed "
                             f"{d.seed}, not the one its name says; delete it to have it "
                             "designed again")
        return d

    def put(self, spec: ManeuverSpec, d: MultisineDesign) -> Path:
        """Keep ``d`` as the design of ``spec`` (atomically)."""
        if not spec.matches(d):
            raise StoreError(f"design of T={d.T_s:g} s, amp={d.amp:g} is not one of {spec}")
        path = self.path(spec)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(json.dumps(d.to_json(), allow_nan=False))
        tmp.replace(path)
        return path
