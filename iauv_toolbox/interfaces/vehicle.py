"""The vehicle-interface contract that the simulator and the MAVLink back end both satisfy."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from .measurements import Measurement, ThrusterCommand


@runtime_checkable
class VehicleInterface(Protocol):
    """A vehicle: a clock, a stream of measurements and thrusters to command.

    The runtime loop only ever calls these methods, so it cannot tell a simulated vehicle
    from a real one. In the simulator :meth:`advance` steps the physics; on the vehicle it
    waits for the clock and gathers what the boards sent.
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

    def advance(self, until_s: float) -> list[Measurement]:
        """Let time run to ``until_s`` and return the measurements delivered meanwhile, in order
        of delivery (a camera frame arrives after its exposure stamp by its latency)."""
        ...

    def close(self) -> None:
        """Release resources (renderer, sockets); safe to call twice."""
        ...
