"""Main effects of a two-level screening design (Table 5) and the factor selection for the next design.

Conventions that reproduce the paper's Table 5 (docs/doe.md):

- effect = mean(y at +1) - mean(y at -1);
- contribution % = effect^2 / sum(effect^2 over the design's factors) x 100 (= SS_factor / sum SS_factors):
  the residual is *not* in the denominator, and the percentages come from the unrounded effects.

The standardized effect of the Pareto chart (Fig. 7) is the t statistic of the main-effects model
coefficient, t = coef / SE(coef) with the residual of the unassigned columns (5 df for 6 factors in 12
runs); when the design leaves no residual, Lenth's pseudo standard error stands in (Lenth 1989).

A replicated design (``doe pb --replicates K``, a ``block`` column) is fitted with its blocks (effect-coded,
``doe.blocks``), and the standard errors, t and p come from the pure error of the replicates (the residual of
the cell-means model with blocks, 11 (K - 1) df for a 12-run PB), not from the residual: the unassigned columns
of a PB design carry interactions as well as noise. ``standardized_by`` says which error was used
(``pure_error``, ``residual`` or ``lenth``). The standard error of an effect is twice that of its coefficient.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy import stats

from beakplanter.errors import FitError, InputError
from doe.formats import DesignTable, Factor, FactorSpace

log = logging.getLogger(__name__)


@dataclass
class ResponseEffects:
    response: str
    effects: dict[str, float]
    contribution_pct: dict[str, float]
    coef: dict[str, float]
    t: dict[str, float]
    p: dict[str, float]
    df_resid: int
    ms_resid: float | None
    ss_total: float
    t_crit: float
    method: str  # "pure_error", "residual" or "lenth"
    se: dict[str, float] | None = None  # standard error of each effect
    df_error: int | None = None  # degrees of freedom of the error that gave se, t and p
    ms_error: float | None = None
    blocks: int = 1

    def ranked(self) -> list[str]:
        # ties (an exact fit makes every t infinite) are broken by the size of the effect
        return sorted(self.effects, key=lambda f: (-abs(np.nan_to_num(self.t[f])), -abs(self.effects[f])))


def _lenth_pse(c: np.ndarray) -> float:
    s0 = 1.5 * np.median(np.abs(c))
    return float(1.5 * np.median(np.abs(c[np.abs(c) < 2.5 * s0]))) if s0 > 0 else 0.0


def main_effects(table: DesignTable, response: str, alpha: float = 0.05) -> ResponseEffects:
    """Effects, contributions and standardized effects of one response of a two-level design."""
    col = table.response_name(response)
    y = table.response(col)
    x = table.coded
    names = table.names
    if not np.all(np.isin(x, (-1.0, 1.0))):
        bad = names[int(np.flatnonzero(~np.all(np.isin(x, (-1.0, 1.0)), axis=0))[0])]
        raise InputError(f"{table.source}: factor {bad} has levels other than -1/+1; main effects need a "
                         f"two-level design (use 'doe fit' for a response surface design)")
    n, k = x.shape
    effects = {}
    for j, f in enumerate(names):
        hi, lo = y[x[:, j] == 1.0], y[x[:, j] == -1.0]
        if hi.size == 0 or lo.size == 0:
            raise InputError(f"{table.source}: factor {f} is never at one of its levels; it has no effect to estimate")
        effects[f] = float(hi.mean() - lo.mean())
    e2 = np.array([effects[f] ** 2 for f in names])
    total = float(e2.sum())
    contribution = {f: (float(100.0 * effects[f] ** 2 / total) if total > 0 else 0.0) for f in names}

    from doe.anova import ols, pure_error
    from doe.blocks import block_columns

    B = block_columns(table.blocks)
    X = np.column_stack([np.ones(n), x, B]) if B.size else np.column_stack([np.ones(n), x])
    if np.linalg.matrix_rank(X) < X.shape[1]:
        raise FitError(f"{table.source}: the factor columns are not independent (of each other or of the blocks); "
                       f"the main effects are aliased")
    res = ols(X, y)  # columns: Intercept, x1..xk (the factors), then the blocks
    beta = np.asarray(res.params)
    df_resid = int(round(res.df_resid))
    ss_total = float(res.centered_tss)
    # the same value in every run (to round-off): no effect is estimable against anything, so no t or p
    constant = ss_total <= n * (1e-12 * float(np.max(np.abs(y)))) ** 2
    xtx_inv = np.asarray(res.normalized_cov_params)
    b = beta[1:k + 1]
    coef = {f: float(beta[j + 1]) for j, f in enumerate(names)}
    ms_resid = float(res.ssr / df_resid) if df_resid > 0 else None
    ss_pe, df_pe, _ = pure_error(x, y, table.blocks) if table.blocks is not None else (0.0, 0, None)
    if df_pe > 0 or df_resid > 0:
        if df_pe > 0:
            ms, df_err, method = ss_pe / df_pe, df_pe, "pure_error"
        else:
            ms, df_err, method = ms_resid, df_resid, "residual"
        if ms * df_err <= 1e-24 * ss_total or constant:  # round-off of an exact fit, not an error estimate
            ms = 0.0
            if not constant:
                log.warning("%s: %s: the %s is zero; standardized effects are undefined", table.source, col,
                            method.replace("_", " "))
        se = np.sqrt(ms * np.diag(xtx_inv)[1:k + 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = b / se if ms > 0 else np.where(b == 0, 0.0, np.inf * np.sign(b))
        p = 2 * stats.t.sf(np.abs(t), df_err)
        t_crit = float(stats.t.ppf(1 - alpha / 2, df_err))
    else:
        ms, df_err = None, None
        pse = _lenth_pse(b)
        d = max(k / 3.0, 1.0)
        se = np.full(k, pse)
        t = b / pse if pse > 0 else np.zeros(k)
        p = 2 * stats.t.sf(np.abs(t), d)
        t_crit = float(stats.t.ppf(1 - alpha / 2, d))
        method = "lenth"
        log.warning("%s: %s: no residual degrees of freedom; standardized effects use Lenth's pseudo standard error",
                    table.source, col)
    if constant:
        log.warning("%s: %s is the same in every run; it has no effects, and no t or p is reported", table.source, col)
        effects = {f: 0.0 for f in names}
        contribution = {f: 0.0 for f in names}
        t = p = np.full(k, np.nan)
    return ResponseEffects(col, effects, contribution, coef, {f: float(v) for f, v in zip(names, t, strict=True)},
                           {f: float(v) for f, v in zip(names, p, strict=True)}, df_resid, ms_resid, ss_total,
                           t_crit, method, se={f: float(2.0 * v) for f, v in zip(names, se, strict=True)},
                           df_error=df_err, ms_error=ms, blocks=table.n_blocks)


def effects_document(table: DesignTable, results: list[ResponseEffects], alpha: float) -> dict:
    """The ``doe.effects/1`` body (schema and provenance are added by the writer)."""
    return {
        "alpha": alpha,
        "runs": table.n_runs,
        "factors": {k: {"low": lo, "high": hi} for k, (lo, hi) in table.factors.items()},
        "fixed": dict(table.fixed),
        "responses": {
            r.response: {
                "factors": {f: {"effect": r.effects[f], "se": (r.se or {}).get(f),
                                "contribution_pct": r.contribution_pct[f], "coef": r.coef[f], "t": r.t[f], "p": r.p[f]}
                            for f in r.effects},
                "ranking": r.ranked(),
                "df_resid": r.df_resid,
                "ms_resid": r.ms_resid,
                "ss_total": r.ss_total,
                "t_crit": r.t_crit,
                "standardized_by": r.method,
                "df_error": r.df_error,
                "ms_error": r.ms_error,
                "blocks": r.blocks,
            }
            for r in results
        },
    }


def _centre(level: dict) -> float:
    return float(f"{(float(level['low']) + float(level['high'])) / 2.0:.12g}")


def _min_p(responses: dict, factor: str, chosen: list[str]) -> float:
    ps = [responses[r]["factors"][factor].get("p") for r in chosen]
    ps = [float(v) for v in ps if v is not None]
    return min(ps) if ps else float("nan")


def select_details(doc: dict, top: int, response: str | None = None, alpha: float | None = None,
                   also: dict[str, int] | None = None, minimum: int = 0) -> tuple[list[str], list[str], dict]:
    """The factors to keep, the ranking, and per kept factor its p values and why it was kept.

    Rule: rank by contribution (mean over the responses, or ``response``'s); keep the ``top`` first. With
    ``alpha`` only factors significant (p < alpha for one of the ranked responses) are kept, at most ``top``;
    if fewer than ``minimum`` are, the next ones by contribution fill up to ``minimum`` (marked
    ``significant: false``). ``also`` adds, per named response, its top M factors by its own contribution
    (the paper: the top factors for Y1 together with the dominant factor for Y2), also under ``alpha``.
    """
    from doe.formats import resolve_response

    factors = doc["factors"]
    responses = doc["responses"]

    def col_of(name: str) -> str:
        col = resolve_response(name)
        if col not in responses:
            raise InputError(f"effects file has no response {name!r} (has: {', '.join(responses)})")
        return col

    chosen = [col_of(response)] if response is not None else list(responses)
    if not 1 <= top <= len(factors):
        raise InputError(f"--top must be between 1 and the number of factors ({len(factors)}), got {top}")

    def ranked(cols: list[str]) -> tuple[list[str], dict[str, float]]:
        score = {f: float(np.mean([responses[r]["factors"][f]["contribution_pct"] for r in cols])) for f in factors}
        return sorted(factors, key=lambda f: -score[f]), score

    def significant(f: str, cols: list[str]) -> bool:
        return alpha is None or bool(_min_p(responses, f, cols) < alpha)

    ranking, score = ranked(chosen)
    keep: dict[str, str] = {}
    for f in ranking:
        if len(keep) < top and significant(f, chosen):
            keep[f] = "top" if response is None else f"top of {chosen[0]}"
    if alpha is None and top < len(ranking) and np.isclose(score[ranking[top - 1]], score[ranking[top]]):
        log.warning("factors %s and %s tie on contribution (%.4g %%); kept %s", ranking[top - 1], ranking[top],
                    score[ranking[top]], ranking[top - 1])
    for name, m in (also or {}).items():
        col = col_of(name)
        own, _ = ranked([col])
        added = 0
        for f in own:
            if added >= m:
                break
            if significant(f, [col]):
                added += 1
                keep.setdefault(f, f"top of {col}")
    for f in ranking:
        if len(keep) >= minimum:
            break
        if f not in keep:
            keep[f] = "fill"
    level = 0.05 if alpha is None else alpha
    details = {}
    for f, why in keep.items():
        by = [why[len("top of "):]] if why.startswith("top of ") else chosen
        details[f] = {"reason": why, "p": {r: responses[r]["factors"][f].get("p") for r in responses},
                      "significant": bool(_min_p(responses, f, by) < level), "alpha": level}
    if not keep:
        raise InputError(f"no factor is significant at alpha = {alpha:g}; run more replicates, raise --alpha, or "
                         f"give --min")
    return [f for f in factors if f in keep], ranking, details


def select_factors(doc: dict, top: int, response: str | None = None, alpha: float | None = None,
                   also: dict[str, int] | None = None, minimum: int = 0) -> tuple[FactorSpace, list[str]]:
    """The factors kept by :func:`select_details`; the rest fixed at their centre.

    Returns the factor space for the next design (selected factors in their original order) and the ranking.
    """
    kept, ranking, _ = select_details(doc, top, response, alpha, also, minimum)
    factors = doc["factors"]
    keep = set(kept)
    space = FactorSpace(
        {f: Factor(float(v["low"]), float(v["high"])) for f, v in factors.items() if f in keep},
        # 12 significant digits: 0.969, not 0.9690000000000001, for a centre far above float noise
        {**{f: _centre(v) for f, v in factors.items() if f not in keep},
         **{k: float(v) for k, v in doc.get("fixed", {}).items()}},
    )
    return space, ranking
