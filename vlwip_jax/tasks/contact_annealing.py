"""The continuation of the contact-implicit jump (:mod:`vlwip_jax.tasks.contact_jump`):
its levels (:class:`ContactAnnealing`) and the order its solves take
(:class:`AnnealingWalk`: bisection toward a failed level, an overall cap).
Plain Python numbers; no solver here."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from vlwip_jax.model.contact import ContactParams

__all__ = ["ContactAnnealing", "AnnealingWalk", "midpoint", "DEPTH_LEVELS", "FLOOR_LEVELS",
           "DEPTH_ANNEALING"]


_SMOOTHING = ContactParams().smoothing

# The depth walk (the pit at 3 % ... 100 % of its depth, no assist): it stalls
# at 14.4 % (docs/planning.md); kept as DEPTH_ANNEALING.
DEPTH_LEVELS = tuple((scale, _SMOOTHING) for scale in
                     (0.03, 0.06, 0.12, 0.18, 0.25, 0.35, 0.5, 0.7, 1.0))
# The virtual-floor walk (the default): the real pit throughout; a stiff floor
# over it whose force's price rises (the plan learns to stay off it), then the
# floor softened at that price, the soft floor's price raised (a dip into it
# costs again), then none (docs/planning.md, issue 13).
FLOOR_LEVELS = (tuple((1.0, _SMOOTHING, price, 6000.0)
                      for price in (0.1, 0.3, 1.0, 3.0, 10.0, 30.0))
                + tuple((1.0, _SMOOTHING, 30.0, k) for k in (3000.0, 1500.0, 600.0, 200.0))
                + tuple((1.0, _SMOOTHING, price, 200.0) for price in (300.0, 3000.0))
                + ((1.0, _SMOOTHING),))


@dataclasses.dataclass(frozen=True)
class ContactAnnealing:
    """The continuation of the contact-implicit jump: ``levels`` of
    ``(terrain_scale, smoothing[, assist_price[, assist_stiffness]])``,
    walked in order.

    ``terrain_scale`` [-] multiplies the terrain's features (the pit's depth,
    the step's rise): a shallow pit is a dip the optimiser can roll into and
    out of. ``smoothing`` [m/s] is the softplus width of the normal impulses
    (:class:`~vlwip_jax.model.contact.ContactParams`). ``assist_price`` [-]
    (default ``inf``: none) prices the planning-only assist, a virtual floor
    under the wheel over the feature of stiffness ``assist_stiffness`` [N/m]
    (:class:`~vlwip_jax.tasks.contact_jump.AssistData`): cheap, the robot can
    coast over the pit on it; dear, a jump is cheaper; soft, it barely holds.
    The last level must be ``(1, the simulator's smoothing)`` with no assist:
    the plan is then physical at the simulator's own settings
    (:meth:`validate`). ``erp`` is the simulator's throughout.
    """

    levels: tuple = FLOOR_LEVELS
    max_bisections: int = 4  # per level: midpoints tried toward a failed level
    max_solves: int = 40  # all solves of the walk together (bisections included)
    # The virtual floor: its window's logistic edges [m], its default
    # stiffness [N/m] (the robot's weight sinks it ~1 cm) and its damping as a
    # fraction of critical on the wheel (2 sqrt(k m_w))
    assist_edge: float = 0.02
    assist_stiffness: float = 6000.0
    assist_damping_ratio: float = 1.0
    # An intermediate level only has to be a good warm start: accepted at this
    # goal violation [m, rad, m/s] ...
    accept_violation: float = 0.05
    # ... and solved with this budget of inner iterations (the last one with
    # the solver options' own)
    intermediate_iterations: int = 200
    # A warm-started level starts its penalties here (its multipliers at 0):
    # above 1 it keeps close to the goal the last level met.
    warm_penalty: float = 10.0
    # The last level is accepted at this goal violation (None: the solver's
    # constraint_tol); the open-loop re-simulation judges the plan anyway.
    final_violation: float | None = 0.02
    # The first solve (from the naive guess) with the warm levels' gentler
    # penalty growth (x3 where a row's violation did not halve, 30 outer
    # iterations) instead of the solver options' own.
    gentle_first: bool = False
    # A first level that fails (nothing accepted yet) is retried with its
    # floor cheaper, at these prices in turn (the walk then climbs from the
    # cheaper floor to the first level's price and on); () to stop instead.
    first_fallback_prices: tuple = (0.03, 0.01)
    # ... and when those fail too, at its own price on a stiffer floor, these
    # stiffnesses [N/m] in turn (a wide pit's first level: docs/planning.md).
    first_fallback_stiffness: tuple = (30000.0,)
    # A walk that stops short of the last level ends with the last accepted
    # level's feedback policy rolled out on the last one (the simulator's own
    # settings, no floor), accepted if it meets the last level's tolerance:
    # a floor priced out to nothing leaves a plan that the last level's solve,
    # its multipliers started at 0, can lose (docs/planning.md).
    final_rollout: bool = True

    def steps(self) -> tuple:
        """``levels`` as ``(terrain_scale, smoothing, assist_price,
        assist_stiffness)``; no assist: price ``inf``, stiffness 0."""
        out = []
        for v in self.levels:
            price = float(v[2]) if len(v) > 2 else math.inf
            stiffness = (float(v[3]) if len(v) > 3 else self.assist_stiffness) if (
                math.isfinite(price)) else 0.0
            out.append((float(v[0]), float(v[1]), price, stiffness))
        return tuple(out)

    def validate(self) -> "ContactAnnealing":
        if not self.levels:
            raise ValueError("ContactAnnealing.levels is empty")
        for level in self.levels:
            if len(level) not in (2, 3, 4):
                raise ValueError(f"a level is (terrain_scale, smoothing[, assist_price[, "
                                 f"assist_stiffness]]), got {level!r}")
        for scale, smoothing, price, stiffness in self.steps():
            if not (0.0 < scale <= 1.0 and math.isfinite(scale)):
                raise ValueError(f"terrain_scale must lie in (0, 1], got {scale!r}")
            if not (smoothing > 0.0 and math.isfinite(smoothing)):
                raise ValueError(f"smoothing must be positive, got {smoothing!r}")
            if not price > 0.0:
                raise ValueError(f"assist_price must be positive (inf: no assist), got "
                                 f"{price!r}")
            if math.isfinite(price) and not (stiffness > 0.0 and math.isfinite(stiffness)):
                raise ValueError(f"assist_stiffness must be positive, got {stiffness!r}")
        own = (1.0, _SMOOTHING, math.inf, 0.0)
        if self.steps()[-1] != own:
            raise ValueError(f"the last level must be the simulator's own settings (1.0, "
                             f"{_SMOOTHING}) with no assist, got {self.levels[-1]!r}")
        if not (isinstance(self.max_solves, int) and self.max_solves >= len(self.levels)):
            raise ValueError(f"max_solves must be an int >= the {len(self.levels)} levels, "
                             f"got {self.max_solves!r}")
        if not (isinstance(self.max_bisections, int) and self.max_bisections >= 0):
            raise ValueError(f"max_bisections must be an int >= 0, got "
                             f"{self.max_bisections!r}")
        for name in ("assist_edge", "assist_stiffness", "assist_damping_ratio",
                     "warm_penalty", "accept_violation"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{name} must be positive, got {v!r}")
        prices = tuple(self.first_fallback_prices)
        if any(not (isinstance(v, (int, float)) and 0 < v < math.inf) for v in prices) or list(
                prices) != sorted(prices, reverse=True):
            raise ValueError(f"first_fallback_prices must be positive and decreasing, got "
                             f"{self.first_fallback_prices!r}")
        if not isinstance(self.final_rollout, bool):
            raise ValueError(f"final_rollout must be a bool, got {self.final_rollout!r}")
        stiff = tuple(self.first_fallback_stiffness)
        if any(not (isinstance(v, (int, float)) and 0 < v < math.inf) for v in stiff) or list(
                stiff) != sorted(stiff):
            raise ValueError(f"first_fallback_stiffness must be positive and increasing, got "
                             f"{self.first_fallback_stiffness!r}")
        if self.final_violation is not None and not (
                self.final_violation > 0 and math.isfinite(self.final_violation)):
            raise ValueError(f"final_violation must be positive or None, got "
                             f"{self.final_violation!r}")
        return self


DEPTH_ANNEALING = ContactAnnealing(levels=DEPTH_LEVELS, warm_penalty=1.0, final_violation=None)


def midpoint(last: tuple, target: tuple) -> tuple:
    """The bisection level between ``last`` (accepted) and ``target``
    (:meth:`ContactAnnealing.steps` tuples): the geometric mean of each
    entry; toward no assist from an assisted level (price ``inf``, stiffness
    0), ten times the price and a tenth of the stiffness."""
    out = []
    for a, b in zip(last, target):
        if math.isinf(a) and math.isinf(b):
            out.append(math.inf)
        elif math.isinf(a) or math.isinf(b):
            out.append(10.0 * min(a, b))
        elif a == 0.0 or b == 0.0:
            out.append(0.1 * max(a, b))
        else:
            out.append(float(np.sqrt(a * b)))
    return tuple(out)


class AnnealingWalk:
    """The order of the walk's solves over ``annealing``'s levels: after a
    failed level, its midpoint toward the last accepted one (:func:`midpoint`),
    at most ``max_bisections`` in a row; at most ``max_solves`` in all. Before
    any level is accepted, a failed assisted first level is retried with the
    floor priced at ``first_fallback_prices`` in turn (where cheaper than its
    own), then at its own price on the floors of ``first_fallback_stiffness``
    (where stiffer than its own); once one of these is accepted, the walk goes
    on to the first level itself.

    ``next()`` gives the next level ``(scale, smoothing, price, stiffness)`` or ``None``
    (done: the last level accepted, a level failed before any was accepted,
    the bisections or the solves spent); ``report(accepted)`` says how it went.
    """

    def __init__(self, annealing: ContactAnnealing):
        self.annealing = annealing.validate()
        self.targets = list(annealing.steps())
        self.index = 0
        self.bisections = 0
        self.solves = 0
        self.last = None  # the last accepted level
        self.stopped = False
        # the first level's easier variants, in the order they are tried
        # while nothing is accepted; `tried` of them so far
        scale, smoothing, price, stiffness = self.targets[0]
        self.first_fallbacks = [] if not math.isfinite(price) else (
            [(scale, smoothing, float(p), stiffness)
             for p in annealing.first_fallback_prices if p < price]
            + [(scale, smoothing, price, float(k))
               for k in annealing.first_fallback_stiffness if k > stiffness])
        self.tried = 0

    def next(self):
        if (self.stopped or self.index >= len(self.targets)
                or self.solves >= self.annealing.max_solves):
            return None
        return self.targets[self.index]

    @property
    def final(self) -> bool:
        """The level ``next()`` gave is the last one."""
        return self.index == len(self.targets) - 1

    @property
    def reached_final(self) -> bool:
        return self.last is not None and tuple(self.last) == self.annealing.steps()[-1]

    def report(self, accepted: bool) -> None:
        level = self.targets[self.index]
        self.solves += 1
        if accepted:
            self.last, self.index, self.bisections = level, self.index + 1, 0
            return
        if self.last is None:
            if self.tried >= len(self.first_fallbacks):
                self.stopped = True
                return
            eased = self.first_fallbacks[self.tried]
            if self.tried:  # an easier variant failed too: the next one instead
                self.targets[self.index] = eased
            else:
                self.targets.insert(self.index, eased)
            self.tried += 1
            return
        if self.bisections >= self.annealing.max_bisections:
            self.stopped = True
            return
        self.bisections += 1
        self.targets.insert(self.index, midpoint(self.last, level))
