"""Latched failsafes with a record of every trigger and recovery (used by both ends of the link).

A failsafe watches one condition. When it becomes true the failsafe *triggers*: it latches,
acts once (the owner reads :attr:`Failsafe.active` and makes thrust neutral, disarms, ends the
mission), and the trigger is logged with its time and reason. When the condition clears it
*recovers*, also logged; what recovery allows is the owner's rule (ArduSub's conventions,
REFERENCE §5). The owner reports active failsafes through STATUSTEXT and HEARTBEAT
``system_status`` CRITICAL.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

log = logging.getLogger(__name__)


@dataclass
class FailsafeEvent:
    """One trigger or recovery."""

    name: str
    event: str  # "trigger" | "recovery"
    t_s: float
    detail: str

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "event": self.event, "t_s": self.t_s, "detail": self.detail}


@dataclass
class Failsafe:
    """A latched failsafe named ``name``."""

    name: str
    active: bool = False
    triggers: int = 0
    events: list[FailsafeEvent] = field(default_factory=list)

    def update(self, condition: bool, t_s: float, detail: str) -> str | None:
        """Feed the watched condition at ``t_s``; returns "trigger" / "recovery" on a change."""
        if condition and not self.active:
            self.active = True
            self.triggers += 1
            self.events.append(FailsafeEvent(self.name, "trigger", t_s, detail))
            log.warning("failsafe %s triggered at %.2f s: %s", self.name, t_s, detail)
            return "trigger"
        if not condition and self.active:
            self.active = False
            self.events.append(FailsafeEvent(self.name, "recovery", t_s, detail))
            log.warning("failsafe %s recovered at %.2f s: %s", self.name, t_s, detail)
            return "recovery"
        return None


class FailsafeSet:
    """The failsafes of one side, by name."""

    def __init__(self, *names: str) -> None:
        self.by_name = {n: Failsafe(n) for n in names}

    def __getitem__(self, name: str) -> Failsafe:
        return self.by_name[name]

    @property
    def any_active(self) -> bool:
        return any(f.active for f in self.by_name.values())

    def active_names(self) -> list[str]:
        return [n for n, f in self.by_name.items() if f.active]

    def events(self) -> list[dict[str, Any]]:
        """Every trigger and recovery of every failsafe, in time order."""
        ev = [e for f in self.by_name.values() for e in f.events]
        return [e.as_dict() for e in sorted(ev, key=lambda e: e.t_s)]

    def report(self) -> dict[str, Any]:
        return {
            "triggers": {n: f.triggers for n, f in self.by_name.items()},
            "active": self.active_names(),
            "events": self.events(),
        }


__all__ = ["Failsafe", "FailsafeEvent", "FailsafeSet"]
