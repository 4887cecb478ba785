"""Derringer–Suich desirability functions, as Design-Expert defines them.

One response ``y`` is mapped to ``d in [0, 1]`` by a ramp between its lower and upper limits ``L < U``:

- ``min``: ``d = 1`` for ``y <= L``, ``((U - y) / (U - L)) ** w`` between, ``0`` for ``y >= U``;
- ``max``: ``d = 0`` for ``y <= L``, ``((y - L) / (U - L)) ** w`` between, ``1`` for ``y >= U``;
- ``target`` ``T`` (``L < T < U``): ``((y - L) / (T - L)) ** w1`` below ``T``, ``((U - y) / (U - T)) ** w2`` above,
  ``0`` outside ``[L, U]``;
- ``range``: ``d = 1`` inside ``[L, U]``, ``0`` outside.

The overall desirability is the importance-weighted geometric mean ``D = (prod d_i ** r_i) ** (1 / sum r_i)``
(the paper's eq. 6 with equal importance). Design-Expert's defaults are used unless told otherwise: limits =
the observed minimum and maximum of the response over the design runs, weight 1, importance 3 ("+++", the
middle of its 1–5 scale; with equal importances the value does not matter).

Because ``d`` is clipped, ``D`` is flat (``D = 1``) wherever every response is already beyond its limit, and
a plain maximiser may stop anywhere on that plateau. :meth:`Desirability.extended` is the same ramp without
the clip at 1 (``min``: ``(U - y) / (U - L)`` may exceed 1); the search uses it only to break ties between
points of equal ``D`` (prefer the point that beats the limits by the most), never to rank points of
different ``D``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from beakplanter.errors import InputError

GOAL_KINDS = ("min", "max", "target", "range")
DEFAULT_IMPORTANCE = 3.0
DEFAULT_WEIGHT = 1.0


@dataclass(frozen=True)
class Goal:
    """The desirability ramp of one response (see the module docstring for the formulas)."""

    response: str
    kind: str
    low: float
    high: float
    target: float | None = None
    weight: float = DEFAULT_WEIGHT
    weight_high: float | None = None  # upper ramp of a target goal; None = same as ``weight``
    importance: float = DEFAULT_IMPORTANCE

    def __post_init__(self) -> None:
        name = self.response
        if self.kind not in GOAL_KINDS:
            raise InputError(f"{name}: unknown goal {self.kind!r}; use one of {', '.join(GOAL_KINDS)}")
        for label, value in (("lower limit", self.low), ("upper limit", self.high)):
            if not math.isfinite(value):
                raise InputError(f"{name}: {label} {value} is not a finite number; give --limits {name}=L:U")
        if not self.low < self.high:
            raise InputError(f"{name}: lower limit {self.low:g} is not below upper limit {self.high:g}; "
                             f"give --limits {name}=L:U with L < U")
        if self.kind == "target":
            if self.target is None or not math.isfinite(self.target):
                raise InputError(f"{name}: a target goal needs a finite target value; use --goal {name}=target:T")
            if not self.low < self.target < self.high:
                raise InputError(f"{name}: target {self.target:g} is not strictly inside the limits "
                                 f"[{self.low:g}, {self.high:g}]; move the target or widen --limits {name}=L:U")
        for label, value in (("weight", self.weight), ("weight", self.w_high)):
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"{name}: {label} {value:g} must be a positive number; use --weight {name}=W")
        if not (math.isfinite(self.importance) and self.importance > 0):
            raise InputError(f"{name}: importance {self.importance:g} must be a positive number; "
                             f"use --importance {name}=I (Design-Expert uses 1 to 5)")

    @property
    def w_high(self) -> float:
        return self.weight if self.weight_high is None else self.weight_high

    def individual(self, y: np.ndarray) -> np.ndarray:
        """``d(y)`` in [0, 1], elementwise."""
        return np.clip(self._ramp(np.asarray(y, dtype=float)), 0.0, 1.0)

    def extended(self, y: np.ndarray) -> np.ndarray:
        """``d(y)`` without the clip at 1 (still 0 below the ramp): a tie-breaker on the ``D = 1`` plateau."""
        y = np.asarray(y, dtype=float)
        if self.kind in ("target", "range"):
            return self.individual(y)
        lo, hi, w = self.low, self.high, self.weight
        t = (hi - y) / (hi - lo) if self.kind == "min" else (y - lo) / (hi - lo)
        return np.maximum(t, 0.0) ** w

    def _ramp(self, y: np.ndarray) -> np.ndarray:
        lo, hi = self.low, self.high
        if self.kind == "min":
            return np.clip((hi - y) / (hi - lo), 0.0, 1.0) ** self.weight
        if self.kind == "max":
            return np.clip((y - lo) / (hi - lo), 0.0, 1.0) ** self.weight
        if self.kind == "range":
            return ((y >= lo) & (y <= hi)).astype(float)
        t = float(self.target)
        below = np.clip((y - lo) / (t - lo), 0.0, 1.0) ** self.weight
        above = np.clip((hi - y) / (hi - t), 0.0, 1.0) ** self.w_high
        return np.where(y <= t, below, above)

    def as_dict(self) -> dict:
        doc = {"goal": self.kind, "low": self.low, "high": self.high, "weight": self.weight,
               "importance": self.importance}
        if self.kind == "target":
            doc["target"] = self.target
            doc["weight_high"] = self.w_high
        return doc


def default_goal(response: str, kind: str, observed: Sequence[float], *, target: float | None = None,
                 limits: tuple[float, float] | None = None, weight: float = DEFAULT_WEIGHT,
                 weight_high: float | None = None, importance: float = DEFAULT_IMPORTANCE) -> Goal:
    """A goal with Design-Expert's default limits (observed min and max) unless ``limits`` is given."""
    if limits is None:
        obs = np.asarray(observed, dtype=float)
        obs = obs[np.isfinite(obs)]
        if obs.size == 0:
            raise InputError(f"{response}: no observed values to take the default limits from; "
                             f"give --limits {response}=L:U")
        limits = (float(obs.min()), float(obs.max()))
        if limits[0] == limits[1]:
            raise InputError(f"{response}: every observed value is {limits[0]:g}, so the default limits "
                             f"collapse; give --limits {response}=L:U")
    return Goal(response, kind, float(limits[0]), float(limits[1]), target=target, weight=weight,
                weight_high=weight_high, importance=importance)


@dataclass(frozen=True)
class Desirability:
    """The overall desirability of several responses: importance-weighted geometric mean of their ``d``."""

    goals: tuple[Goal, ...]

    def __post_init__(self) -> None:
        if not self.goals:
            raise InputError("no goals given; use --goal NAME=min|max|target:T|range for at least one response")
        names = [g.response for g in self.goals]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InputError(f"goal for {', '.join(dup)} given more than once; give one --goal per response")

    @property
    def responses(self) -> list[str]:
        return [g.response for g in self.goals]

    def individual(self, y: np.ndarray) -> np.ndarray:
        """``y`` (..., m) in goal order -> ``d`` (..., m)."""
        y = self._check(y)
        return np.stack([g.individual(y[..., i]) for i, g in enumerate(self.goals)], axis=-1)

    def __call__(self, y: np.ndarray) -> np.ndarray:
        """``y`` (..., m) -> ``D`` (...)."""
        return self.combine(self.individual(y))

    def extended(self, y: np.ndarray) -> np.ndarray:
        """The tie-breaking overall score: the same mean of the unclipped ramps."""
        y = self._check(y)
        return self.combine(np.stack([g.extended(y[..., i]) for i, g in enumerate(self.goals)], axis=-1))

    def combine(self, d: np.ndarray) -> np.ndarray:
        """Importance-weighted geometric mean over the last axis; any ``d = 0`` gives ``D = 0``."""
        r = np.array([g.importance for g in self.goals], dtype=float)
        d = np.asarray(d, dtype=float)
        with np.errstate(divide="ignore"):
            logs = np.where(d > 0, np.log(np.where(d > 0, d, 1.0)), -np.inf)
        return np.exp((logs * r).sum(axis=-1) / r.sum())

    def with_goal(self, goal: Goal) -> Desirability:
        return replace(self, goals=tuple(goal if g.response == goal.response else g for g in self.goals))

    def _check(self, y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, dtype=float)
        if y.shape[-1:] != (len(self.goals),):
            raise ValueError(f"expected responses with last axis {len(self.goals)}, got shape {y.shape}")
        return y
