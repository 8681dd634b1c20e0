"""The vehicle-interface contract that the simulator and the MAVLink back end both satisfy."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from .measurements import Measurement, ThrusterCommand


@dataclass(frozen=True)
class VehicleHealth:
    """What a vehicle says of itself at one instant.

    A simulator is always healthy. On the real vehicle ``boards_alive`` is False once a board's
    heartbeat has not been heard for the configured timeout, ``sensors_fresh`` is False once a
    sensor the mission cannot fly without (attitude, depth) has been silent for longer than
    its stale limit, and ``armed`` is False while the thruster board refuses commands.
    ``detail`` names what is wrong, in one line, when anything is.
    """

    boards_alive: bool = True
    sensors_fresh: bool = True
    armed: bool = True
    detail: str = ""

    @property
    def ok(self) -> bool:
        """True when the mission may go on commanding thrust."""
        return self.boards_alive and self.sensors_fresh and self.armed


@runtime_checkable
class VehicleInterface(Protocol):
    """A vehicle: a clock, a stream of measurements, its health and thrusters to command.

    The runtime loop only ever calls these methods, so it cannot tell a simulated vehicle
    from a real one. In the simulator :meth:`advance` steps the physics; on the vehicle it
    waits for the clock and gathers what the boards sent. Neither has a ground-truth or a
    contact hook here: those belong to the simulator's own composition (``sim.trial``).
    """

    @property
    def n_thrusters(self) -> int:
        """Number of thrusters (the length of a command's setpoints)."""
        ...

    def clock_s(self) -> float:
        """The vehicle's current time [s] (the clock all measurement stamps use)."""
        ...

    def command(self, cmd: ThrusterCommand) -> None:
        """Set thruster setpoints; they hold until the next command (or a board's timeout)."""
        ...

    def neutral(self) -> None:
        """Command every thruster to zero at once, best effort: never raises, never waits.

        The runtime loop calls it first on any exception, Ctrl-C or SIGTERM, and when the
        link is lost; it must work even when the vehicle is otherwise unusable.
        """
        ...

    def advance(self, until_s: float) -> list[Measurement]:
        """Let time run to ``until_s`` and return the measurements delivered meanwhile, in order
        of delivery (a camera frame arrives after its exposure stamp by its latency). A vehicle
        whose clock already passed ``until_s`` returns at once with what it has."""
        ...

    def health(self) -> VehicleHealth:
        """Boards alive, sensors fresh, thrusters armed (see :class:`VehicleHealth`)."""
        ...

    def diagnostics(self) -> dict[str, Any]:
        """Counters and states for the run report (JSON-able; empty when there are none)."""
        ...

    def close(self) -> None:
        """Release resources (renderer, sockets); safe to call twice."""
        ...
