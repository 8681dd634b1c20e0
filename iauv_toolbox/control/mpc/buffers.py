"""CasADi functions evaluated in place on numpy arrays, without per-call conversions.

A CasADi function called with numpy or ``DM`` arguments converts every argument, allocates its
work vectors and converts its outputs back on every call; for the MPC's small, frequently
called functions that costs more than the evaluation. ``casadi.Function.buffer`` binds arrays
to the inputs and outputs once and keeps one work memory: the same function on the same
values, evaluated in place.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class FunctionBuffers:
    """A CasADi function evaluated in place on numpy arrays (``casadi.Function.buffer``).

    One (nnz,) float64 array per input (``inputs``) and output (``outputs``) by name, in the
    function's nonzero order, bound once; :meth:`__call__` evaluates the function on the
    inputs' current values and writes the outputs. An input left unbound (``unbound``) is
    the function's default only where that default is zero (CasADi reads a null input as
    zeros).

    Not re-entrant: one evaluation at a time per instance (each controller holds its own).

    Parameters
    ----------
    function : casadi.Function
    unbound : sequence of str
        Inputs not to bind (e.g. empty ones).
    """

    def __init__(self, function: ca.Function, unbound: tuple[str, ...] = ()) -> None:
        self.function = function
        buffer: Any  # its stubs ask for a byte size that the binding takes from the view
        buffer, self._eval = function.buffer()
        self._buffer = buffer
        self.inputs: dict[str, FloatArray] = {}
        self.outputs: dict[str, FloatArray] = {}
        for i, name in enumerate(function.name_in()):
            if name in unbound:
                continue
            a = np.zeros(int(function.nnz_in(i)))
            self._buffer.set_arg(i, a.data)
            self.inputs[name] = a
        for i, name in enumerate(function.name_out()):
            a = np.zeros(int(function.nnz_out(i)))
            self._buffer.set_res(i, a.data)
            self.outputs[name] = a

    def __call__(self) -> None:
        """Evaluate: ``outputs`` from ``inputs``.

        Raises
        ------
        RuntimeError
            The evaluation reported failure (as an ordinary call raises).
        """
        self._eval()
        if self._buffer.ret():
            raise RuntimeError(f"evaluation of {self.function.name()} failed")

    def evaluate(self, *values: FloatArray | float) -> list[FloatArray]:
        """Copy ``values`` into the inputs (in the function's input order), evaluate, and
        return copies of the outputs (in its output order)."""
        for a, v in zip(self.inputs.values(), values, strict=True):
            a[:] = v
        self()
        return [a.copy() for a in self.outputs.values()]

    def stats(self) -> dict[str, Any]:
        """The solver statistics of the last evaluation (as ``casadi.Function.stats``)."""
        return dict(self._buffer.stats())
