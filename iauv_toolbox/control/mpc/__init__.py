"""CasADi model-predictive controller: the ``mpc`` back end of the Controller contract.

Modules, in the order the data flows through them:

``model``
    The 4-DoF Girona 500 prediction model (CasADi expressions, a numpy twin, RK4).
``targets``
    Requests to references and weights (:class:`MpcTarget`, :func:`request_target`).
``observer``
    The body-frame disturbance observer (:func:`disturbance_update`, :func:`lagged_mean_force`).
``problem``
    The optimal-control problem, its solver and warm starts (:class:`MpcProblem`).
``buffers``
    CasADi functions evaluated in place on numpy arrays (:class:`FunctionBuffers`).
``rti``
    The real-time iteration: one linearisation and one QP per warm step (:class:`RealTimeIteration`).
``codegen``
    The problem's functions as compiled C, cached on disk (``MpcConfig.compiled``).
``controller``
    :class:`MpcController`: observer + problem + the PID fallback behind the Controller contract.
"""

from __future__ import annotations

from .buffers import FunctionBuffers
from .controller import MpcController, MpcStepInfo, state_vector
from .model import (
    CONTROLLED_ROWS,
    N_DIST,
    N_STATE,
    MpcModelParams,
    discrete_dynamics,
    discrete_dynamics_dt,
    model_params,
    rk4,
    state_derivative_cs,
    state_derivative_np,
    step_np,
    thruster_allocation_matrix,
)
from .observer import disturbance_update, lagged_mean_force
from .problem import MpcProblem, MpcSolution
from .rti import RealTimeIteration, RtiResult
from .targets import N_REF, MpcTarget, request_target

__all__ = [
    "CONTROLLED_ROWS",
    "FunctionBuffers",
    "N_DIST",
    "N_REF",
    "N_STATE",
    "MpcController",
    "MpcModelParams",
    "MpcProblem",
    "MpcSolution",
    "MpcStepInfo",
    "MpcTarget",
    "RealTimeIteration",
    "RtiResult",
    "discrete_dynamics",
    "discrete_dynamics_dt",
    "disturbance_update",
    "lagged_mean_force",
    "model_params",
    "request_target",
    "rk4",
    "state_derivative_cs",
    "state_derivative_np",
    "state_vector",
    "step_np",
    "thruster_allocation_matrix",
]
