"""Several flight observers where the mission takes one: the truth scoring and, on a soak, the
resource sampler watch the same flight without the mission knowing there are two."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Sequence

if TYPE_CHECKING:
    from .mission import FlightObserver


class ObserverGroup:
    """Hands every frame and tick to each observer in order; the report is theirs merged (a key
    two observers both report is an error: one would silently hide the other)."""

    def __init__(self, *observers: "FlightObserver | None") -> None:
        self.observers = [o for o in observers if o is not None]

    def frame(self, truth: Any, box: Sequence[float] | None, initial: bool = False) -> None:
        for observer in self.observers:
            observer.frame(truth, box, initial=initial)

    def tick(self, t: float, position_ned: Sequence[float]) -> None:
        for observer in self.observers:
            observer.tick(t, position_ned)

    def report(self) -> dict:
        merged: dict = {}
        for observer in self.observers:
            part = observer.report()
            clash = merged.keys() & part.keys()
            if clash:
                raise ValueError(f"two flight observers report {sorted(clash)}")
            merged.update(part)
        return merged
