"""Exceptions raised by the engine."""
from __future__ import annotations


class SimulationError(RuntimeError):
    """A run was stopped because its state became unphysical.

    Attributes
    ----------
    step : int, the step at which the problem was detected
    particle : int or None, the id of the grain concerned
    value : float, the offending value (overlap ratio, energy, ...)
    kind : str, one of ``"nan"``, ``"overlap"``, ``"energy"`` (or ``"reference"``: a slit-dam barrier run
        whose undisturbed reference run failed)
    """

    def __init__(self, message: str, *, kind: str, step: int, particle: int | None = None,
                 value: float = float("nan")):
        super().__init__(message)
        self.kind = kind
        self.step = step
        self.particle = particle
        self.value = value
