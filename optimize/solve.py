"""The desirability optimum of a set of response models, and its verification against a simulation.

The models are anything with the ``doe.formats.ResponseModel`` interface (``response``, ``factors`` ordered
``name -> (low, high)``, ``fixed``, ``observed``, ``predict(x_real)``, ``prediction_interval(x_real, alpha)``);
this module never parses a model file. All models must share the same factors, ranges and fixed parameters
(they come from the same design), otherwise their optimum has no meaning.

Response names: a model names its response (``peak_resistance_N``, ``adhered_mass_g``, or ``Y1``/``Y2``);
``Y1`` and ``Y2`` are aliases of ``peak_resistance_N`` and ``adhered_mass_g`` in either direction, so
``--goal Y1=min`` finds a model of ``peak_resistance_N`` and vice versa.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from beakplanter.errors import FitError, InputError
from optimize.desirability import Desirability, default_goal
from optimize.formats import Optimum, Verification, VerifyRow
from optimize.pareto import ParetoFront, pareto_front
from optimize.search import SearchResult, maximize

log = logging.getLogger(__name__)

ALIASES = {"Y1": "peak_resistance_N", "Y2": "adhered_mass_g"}
_REVERSE = {v: k for k, v in ALIASES.items()}


def resolve_name(name: str, available: Sequence[str], what: str = "response") -> str:
    """The entry of ``available`` that ``name`` means (exact, or through the Y1/Y2 aliases)."""
    if name in available:
        return name
    for alt in (ALIASES.get(name), _REVERSE.get(name)):
        if alt is not None and alt in available:
            return alt
    raise InputError(f"unknown {what} {name!r}; the models give {', '.join(available)}"
                     + (" (Y1/Y2 are aliases of peak_resistance_N/adhered_mass_g)" if what == "response" else ""))


@dataclass
class ModelSet:
    """Models of different responses over one design box."""

    models: list
    paths: list[str]
    factors: dict[str, tuple[float, float]] = field(init=False)
    fixed: dict[str, float] = field(init=False)

    def __post_init__(self) -> None:
        if not self.models:
            raise InputError("no model files given; pass the MODEL.json files written by 'doe fit'")
        first, p0 = self.models[0], self.paths[0]
        self.factors = {k: (float(v[0]), float(v[1])) for k, v in first.factors.items()}
        self.fixed = {k: float(v) for k, v in (first.fixed or {}).items()}
        for m, p in zip(self.models[1:], self.paths[1:], strict=True):
            if list(m.factors) != list(self.factors):
                raise InputError(f"{p}: factors {', '.join(m.factors)} differ from {p0}'s "
                                 f"{', '.join(self.factors)}; fit every model on the same design")
            for name, (lo, hi) in self.factors.items():
                mlo, mhi = m.factors[name]
                if not (math.isclose(mlo, lo, rel_tol=1e-9, abs_tol=1e-12)
                        and math.isclose(mhi, hi, rel_tol=1e-9, abs_tol=1e-12)):
                    raise InputError(f"{p}: factor {name} range [{mlo:g}, {mhi:g}] differs from {p0}'s "
                                     f"[{lo:g}, {hi:g}]; fit every model on the same design")
            mfixed = dict(m.fixed or {})
            if set(mfixed) != set(self.fixed) or any(not math.isclose(float(mfixed[k]), v, rel_tol=1e-9)
                                                     for k, v in self.fixed.items()):
                raise InputError(f"{p}: fixed parameters differ from {p0}'s; fit every model on the same design")
        for name, (lo, hi) in self.factors.items():
            if not lo < hi:
                raise InputError(f"{p0}: factor {name} has low {lo:g} >= high {hi:g}; refit the model")
        names = self.names
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InputError(f"two models of the same response {', '.join(dup)}; give one model per response")

    @property
    def names(self) -> list[str]:
        return [str(m.response) for m in self.models]

    @property
    def lower(self) -> np.ndarray:
        return np.array([lo for lo, _ in self.factors.values()])

    @property
    def upper(self) -> np.ndarray:
        return np.array([hi for _, hi in self.factors.values()])

    def model(self, name: str):
        return self.models[self.names.index(resolve_name(name, self.names))]

    def sample(self, n: int, names: Sequence[str] | None = None, seed: int = 0) -> np.ndarray:
        """Predictions at ``n`` uniformly random settings of the box: the reachable set, for plots."""
        rng = np.random.default_rng(seed)
        return self.predict(self.lower + rng.random((n, len(self.factors))) * (self.upper - self.lower), names)

    def predict(self, x: np.ndarray, names: Sequence[str] | None = None) -> np.ndarray:
        """``x`` (n, k) real units -> (n, m) predictions, columns in ``names`` order (default: model order)."""
        ms = self.models if names is None else [self.model(n) for n in names]
        return np.stack([np.asarray(m.predict(x), dtype=float).reshape(len(x)) for m in ms], axis=-1)


@dataclass
class GoalSpec:
    """What the command line says about one response; limits default to the observed range."""

    kind: str
    target: float | None = None
    limits: tuple[float, float] | None = None
    weight: float = 1.0
    weight_high: float | None = None
    importance: float = 3.0


def build_desirability(ms: ModelSet, goals: Mapping[str, str | tuple[str, float | None]],
                       limits: Mapping[str, tuple[float, float]] | None = None,
                       weights: Mapping[str, float | tuple[float, float]] | None = None,
                       importances: Mapping[str, float] | None = None) -> Desirability:
    """Goals keyed by response name (aliases allowed). ``goals[name]`` is a kind or ``(kind, target)``.

    An empty ``goals`` means "minimise every response" (the paper's eq. 5). Limits, weights and importances
    for a response without a goal are an error, so a typo cannot silently drop a setting.
    """
    limits, weights, importances = dict(limits or {}), dict(weights or {}), dict(importances or {})
    if not goals:
        goals = {n: "min" for n in ms.names}
    resolved = {}
    for name, spec in goals.items():
        key = resolve_name(name, ms.names)
        if key in resolved:
            raise InputError(f"goal for {key} given more than once (as {name!r}); give one --goal per response")
        resolved[key] = (spec, None) if isinstance(spec, str) else tuple(spec)
    for label, table in (("--limits", limits), ("--weight", weights), ("--importance", importances)):
        for name in table:
            key = resolve_name(name, ms.names)
            if key not in resolved:
                raise InputError(f"{label} {name}=... given but {name} has no --goal; add --goal {name}=min|max|...")

    def lookup(table, key):
        for name, v in table.items():
            if resolve_name(name, ms.names) == key:
                return v
        return None

    out = []
    for key, (kind, target) in resolved.items():
        observed = np.asarray(ms.model(key).observed, dtype=float)
        if lookup(limits, key) is None and observed.size and np.ptp(observed) == 0:
            # Every design run gave the same value (e.g. no soil adheres in any run): the response cannot
            # rank one setting above another, and its default limits would be empty. Leave it out of D.
            log.warning("%s is %g in every design run: it cannot steer the optimum and is left out of D; "
                        "give --limits %s=L:U to keep it", key, observed[0], key)
            continue
        w = lookup(weights, key)
        w_lo, w_hi = (w if isinstance(w, tuple) else (w, None)) if w is not None else (1.0, None)
        imp = lookup(importances, key)
        out.append(default_goal(key, kind, ms.model(key).observed, target=target, limits=lookup(limits, key),
                                weight=float(w_lo), weight_high=w_hi,
                                importance=3.0 if imp is None else float(imp)))
    if not out:
        raise InputError("every response is the same in every design run: there is nothing to optimise; "
                         "check the runs' metrics")
    return Desirability(tuple(out))


@dataclass
class FrontResult:
    front: ParetoFront
    desirability: Desirability  # min/max goals of both responses (min where none was given)
    d: np.ndarray  # overall desirability of each front point


def front_of_models(ms: ModelSet, goals: Mapping[str, tuple[str, float | None]],
                    limits: Mapping[str, tuple[float, float]] | None = None,
                    weights: Mapping[str, float | tuple[float, float]] | None = None,
                    importances: Mapping[str, float] | None = None, n_points: int = 40) -> FrontResult:
    """The Pareto front of exactly two models; each response is minimised unless its goal says max."""
    names = ms.names
    if len(names) != 2:
        raise InputError(f"a Pareto front needs exactly two models, got {len(names)}")
    full: dict[str, tuple[str, float | None]] = {n: ("min", None) for n in names}
    given = set()
    for name, spec in goals.items():
        kind, target = (spec, None) if isinstance(spec, str) else spec
        if kind not in ("min", "max"):
            raise InputError(f"--goal {name}={kind}: a Pareto front needs a min or max goal for each response")
        key = resolve_name(name, names)
        if key in given:
            raise InputError(f"goal for {key} given more than once (as {name!r}); give one --goal per response")
        given.add(key)
        full[key] = (kind, target)
    desir = build_desirability(ms, full, limits, weights, importances)
    front = pareto_front(lambda x: ms.predict(x, names), ms.lower, ms.upper, senses=[full[n][0] for n in names],
                         n_points=n_points)
    used = [names.index(r) for r in desir.responses]  # a constant response is left out of D
    return FrontResult(front, desir, desir(front.y[:, used]))


def dropped_from_d(ms: ModelSet, desir: Desirability) -> dict[str, dict]:
    """The responses of ``ms`` that ``desir`` leaves out, each with why: ``reason`` "constant" (the same
    ``value`` in all ``n_runs`` design runs: the simulation did not resolve it, so it cannot steer the optimum)
    or "no goal"; ``note`` says it in words for a report."""
    out = {}
    for m in ms.models:
        name = str(m.response)
        if name in desir.responses:
            continue
        obs = np.asarray(m.observed, dtype=float)
        if obs.size and np.ptp(obs) == 0:
            out[name] = {"reason": "constant", "value": float(obs[0]), "n_runs": int(obs.size),
                         "note": f"{name} is {obs[0]:g} in every one of the {obs.size} design runs: not resolved "
                                 f"by the simulation, so it cannot steer the optimum and D is the other "
                                 f"responses' alone"}
        else:
            out[name] = {"reason": "no goal", "note": f"{name} has no goal, so D leaves it out"}
    return out


def _t_interval(model, x: np.ndarray, alpha: float) -> tuple[float, float]:
    lo, hi = model.prediction_interval(x[None], alpha=alpha)
    return float(np.ravel(lo)[0]), float(np.ravel(hi)[0])


def solve(ms: ModelSet, desir: Desirability, *, seed: int = 0, n_starts: int = 32, grid_levels: int = 3,
          alpha: float = 0.05, max_solutions: int = 20, de_popsize: int = 15, de_maxiter: int = 300) -> Optimum:
    """Maximise the overall desirability over the models' factor box and describe the optimum."""
    names = desir.responses

    def D(x):
        return desir(ms.predict(x, names))

    def tie(x):
        return desir.extended(ms.predict(x, names))

    res: SearchResult = maximize(D, ms.lower, ms.upper, tiebreak=tie, seed=seed, n_starts=n_starts,
                                 grid_levels=grid_levels, max_solutions=max_solutions, de_popsize=de_popsize,
                                 de_maxiter=de_maxiter)
    fnames = list(ms.factors)
    best = res.best
    if not best.value > 0:
        # Design-Expert's "no solutions found": an arbitrary point of a D = 0 box must not become a planter.
        goals_txt = ", ".join(f"{g.response} ({g.kind} within {g.low:g}..{g.high:g})" for g in desir.goals)
        raise FitError(f"no factor setting in the design box gives D > 0 for {goals_txt}; "
                       f"widen --limits or change the goals")
    all_names = ms.names

    def describe(x, value, flags, source, rank):
        y = ms.predict(x[None], names)[0]
        d = desir.individual(y)
        return {"rank": rank, "factors": dict(zip(fnames, map(float, x), strict=True)),
                "predicted": dict(zip(names, map(float, y), strict=True)),
                "d": dict(zip(names, map(float, d), strict=True)), "D": float(value),
                "on_boundary": [{"factor": fnames[a], "side": s} for a, s in flags], "source": source}

    # Like Design-Expert, list only settings that meet every goal somewhat (D > 0).
    found = [s for s in res.solutions if s.value > 0]
    solutions = [describe(s.x, s.value, s.on_boundary, s.source, i + 1) for i, s in enumerate(found)]
    top = solutions[0]
    predicted = dict(zip(all_names, map(float, ms.predict(best.x[None])[0]), strict=True))
    pis = {}
    for m in ms.models:
        lo, hi = _t_interval(m, best.x, alpha)
        pis[str(m.response)] = {"low": lo, "high": hi, "alpha": alpha}
    if top["on_boundary"]:
        log.warning("the optimum lies on the design-box boundary (%s): the models are not valid beyond it",
                    ", ".join(f"{b['factor']} {b['side']}" for b in top["on_boundary"]))
    plateau = None
    if res.plateau is not None:
        p = res.plateau
        plateau = {"level": p.level, "fraction_of_box": p.fraction,
                   "bounds": {n: [float(a), float(b)] for n, a, b in zip(fnames, p.lower, p.upper, strict=True)},
                   "centroid": dict(zip(fnames, map(float, p.centroid), strict=True)),
                   "centroid_D": p.centroid_value,
                   "closest_to_centre": dict(zip(fnames, map(float, p.closest_to_centre), strict=True)),
                   "representative": "largest unclipped desirability (beats the limits by the most)",
                   "n_samples": p.n_samples, "n_inside": p.n_inside}
        log.info("D = %.4g holds on a plateau covering %.3g %% of the design box; reporting its point that "
                 "beats the limits by the most", p.level, 100 * p.fraction)
    search = {"seed": seed, "n_evaluations": res.n_evaluations, "n_starts": n_starts, "grid_levels": grid_levels,
              "de_popsize": de_popsize, "de_maxiter": de_maxiter}
    if res.de is not None:
        search["de"] = {"factors": dict(zip(fnames, map(float, res.de.x), strict=True)), "D": res.de.value}
    return Optimum(factors=top["factors"], fixed=dict(ms.fixed), D=float(best.value), d=top["d"],
                   predicted=predicted, prediction_interval=pis, dropped_from_D=dropped_from_d(ms, desir),
                   goals={g.response: g.as_dict() for g in desir.goals}, solutions=solutions,
                   on_boundary=top["on_boundary"], plateau=plateau, search=search,
                   models=[{"path": p, "response": str(m.response), "model": getattr(m, "model", None),
                            "warnings": list((getattr(m, "doc", None) or {}).get("warnings") or [])}
                           for m, p in zip(ms.models, ms.paths, strict=True)],
                   factor_ranges={n: [lo, hi] for n, (lo, hi) in ms.factors.items()})


def metric_value(metrics, response: str, where: str) -> float:
    """The simulated value of ``response`` in a ``dem_run.metrics/1`` record.

    ``adhered_mass_g`` is the ``contact`` definition (the contract's Y2); ``adhered_mass_<def>_g`` picks
    another definition; any other name is looked up among the run's extra figures.
    """
    name = ALIASES.get(response, response)
    if name == "peak_resistance_N":
        return float(metrics.peak_resistance_N)
    if name == "depth_at_peak_mm":
        return float(metrics.depth_at_peak_mm)
    if name == "adhered_mass_g":
        return float(metrics.adhered_mass_g["contact"])
    if name.startswith("adhered_mass_") and name.endswith("_g"):
        key = name[len("adhered_mass_"):-2]
        if key in metrics.adhered_mass_g:
            return float(metrics.adhered_mass_g[key])
    value = metrics.extra.get(name)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    raise InputError(f"{where}: no figure for response {response!r} in the metrics; it has peak_resistance_N, "
                     f"depth_at_peak_mm, adhered_mass_g ({', '.join(metrics.adhered_mass_g)})")


def verify(opt: Optimum, metrics, metrics_path: str, reference=None, reference_path: str | None = None) -> Verification:
    """Table 9: predicted vs simulated and relative errors; reductions of the simulated values vs a reference."""
    if not opt.predicted:
        raise InputError("the optimum has no predicted responses; regenerate it with 'optimize'")
    rows = []
    for name, pred in opt.predicted.items():
        sim = metric_value(metrics, name, metrics_path)
        rel = abs(sim - pred) / abs(pred) * 100 if pred != 0 else float("nan")
        row = VerifyRow(response=name, predicted=pred, simulated=sim, difference=sim - pred, relative_error_pct=rel)
        pi = opt.prediction_interval.get(name)
        if isinstance(pi, dict) and pi.get("low") is not None and pi.get("high") is not None:
            row.pi_low, row.pi_high = float(pi["low"]), float(pi["high"])
            row.within_pi = bool(row.pi_low <= sim <= row.pi_high)
        if reference is not None:
            ref = metric_value(reference, name, reference_path or "reference")
            row.reference = ref
            row.reduction_pct = (ref - sim) / ref * 100 if ref != 0 else float("nan")
        rows.append(row)
    return Verification(rows=rows, factors=dict(opt.factors), run_id=getattr(metrics, "run_id", None),
                        reference_run_id=None if reference is None else getattr(reference, "run_id", None))

