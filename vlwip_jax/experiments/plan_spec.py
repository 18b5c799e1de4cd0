"""The data of ``vlwip plan``: the request (:class:`PlanOptions`), one task
ready to solve (:class:`PlanSpec`), how a task is planned (:class:`Planner`)
and the solved, checked plan (:class:`PlanResult`)."""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import numpy as np

from vlwip_jax import ocp
from vlwip_jax.experiments.common import RequestError
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.tasks.checks import PlanCheck

__all__ = ["PlanOptions", "PlanSpec", "Planner", "PlanResult", "TIMING_MODES",
           "JUMP_SOLVERS", "FLIGHT", "or_default", "check_reach"]

TIMING_MODES = ("total", "phases")
JUMP_SOLVERS = ("shooting", "continuation")
FLIGHT = 1  # phase label of the flight intervals


class PlanOptions(NamedTuple):
    """Overrides of a task's numbers (``None``: the task's own).

    Attributes:
      horizon: ``T`` [s].
      intervals: ``N`` (jump: split in the task's pre:flight:post proportions).
      x_goal: goal wheel position [m] (drive, jump).
      gap_start, gap_end: wheel-centre x of the gap's edges [m] (jump).
      optimize_time: jump: ``"total"`` or ``"phases"`` timing optimisation first.
      timing_steps: optimiser steps of ``optimize_time`` and of the lift-off time.
      theta0: swingup: the pitch lying on the support [rad].
      liftoff_window: swingup: the end of the lift-off window [s] (it starts at 0).
      liftoff_time: swingup: a fixed lift-off time [s] (``None``: optimised).
      contact_implicit: jump: plan through the contact simulator, no mode
        schedule (:mod:`vlwip_jax.tasks.contact_jump`).
      step_height: jump --contact-implicit: a step up of this rise [m] at
        x = 1 m instead of the pit.
      landing_margin: jump --contact-implicit: plan on the pit widened by this
        [m] on the far side (``None``: the task's default).
      landing_rise: jump --contact-implicit: ... and its far ground raised by
        this [m] (``None``: the task's default).
      gentle_first: jump --contact-implicit: the walk's first solve with the
        warm levels' gentler penalty growth (``ContactAnnealing.gentle_first``).
      contact_sweeps: jump --contact-implicit: the contact model's Gauss-Seidel
        sweeps in the planner and its check (``None``: the task's default, 1).
      solver: jump: ``"shooting"`` (``None`` means it: one multiple-shooting
        solve from the naive knots, the walk if that one does not converge,
        :func:`vlwip_jax.tasks.solve_jump_default`) or ``"continuation"``
        (the walk of :func:`vlwip_jax.tasks.solve_jump` alone).
    """

    horizon: float | None = None
    intervals: int | None = None
    x_goal: float | None = None
    gap_start: float | None = None
    gap_end: float | None = None
    optimize_time: str | None = None
    timing_steps: int = 25
    theta0: float | None = None
    liftoff_window: float | None = None
    liftoff_time: float | None = None
    contact_implicit: bool = False
    step_height: float | None = None
    landing_margin: float | None = None
    landing_rise: float | None = None
    gentle_first: bool = False
    contact_sweeps: int | None = None
    solver: str | None = None


class PlanSpec(NamedTuple):
    """One planning task ready to solve, plus what its outputs need."""

    name: str
    problem: ocp.Problem
    x0: jax.Array
    U0: jax.Array
    data: object
    dts: np.ndarray  # (N,) [s]
    phase: np.ndarray  # (N,) int
    x_goal: float | None
    gap: tuple[float, float] | None
    z_max: float
    terrain: object
    reduced: bool  # states are the reduced ground state (lift them)
    task: object  # the task dataclass
    warm: object = None  # a converged solution at these numbers (to start the final solve from)
    solver: str = JUMP_SOLVERS[0]  # jump: one of JUMP_SOLVERS
    closed_form: bool = False  # jump, with warm: the warm plan's model (jump_problem(closed_form=))


class Planner(NamedTuple):
    """A planning task: one line of help, and its three steps.

    Attributes:
      help: one line for ``--help``.
      build: ``(params, options) -> PlanSpec``; raises :class:`RequestError`.
      solve: ``(spec) -> (solution, continuation summary or {})``.
      forces: ``(spec, states, controls, check) -> (N, 2)`` ground force.
      check: ``(spec, params, states (N+1, 10), controls (N, 2)) -> (check,
        summary entries, extra arrays)``: the independent check of the plan.
      optimize: ``None`` or ``(spec, params, options, out, progress) -> (spec,
        timing summary or None)``: what to optimise before the final solve.
      solve_twice: solve once to compile and once more to time the solve
        (``False``: one solve, its time includes the compilation).
      optimize_time: what ``--optimize-time`` runs, with ``optimize``'s
        signature (``None``: :func:`~vlwip_jax.experiments.plan_timing.optimize_timing`).
    """

    help: str
    build: Callable[[VLWIPParams, PlanOptions], PlanSpec]
    solve: Callable[[PlanSpec], tuple]
    forces: Callable[[PlanSpec, jax.Array, jax.Array, PlanCheck], np.ndarray]
    check: Callable | None = None
    optimize: Callable | None = None
    solve_twice: bool = True
    optimize_time: Callable | None = None


class PlanResult(NamedTuple):
    """A solved, checked plan: the arrays of ``plan.npz`` and the summary."""

    spec: PlanSpec
    arrays: dict
    summary: dict

    @property
    def converged(self) -> bool:
        return self.summary["converged"]


def or_default(value, default):
    """``value``, or ``default`` where it is ``None`` (an option not given)."""
    return default if value is None else value


def check_reach(x_goal: float, horizon: float, params: VLWIPParams) -> None:
    """Rest to rest at the friction-limited acceleration ``mu g`` reaches
    ``mu g T^2 / 4`` at most; a goal beyond that cannot be feasible."""
    reach = float(params.mu) * float(params.g) * horizon**2 / 4.0
    if abs(x_goal) > reach:
        raise RequestError(f"--x-goal {x_goal:g} m is out of reach in --horizon {horizon:g} s: "
                           f"rest to rest at mu g covers at most {reach:.3g} m")
