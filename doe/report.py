"""The Markdown ANOVA report of `doe fit --report`, laid out like Design-Expert's ANOVA and fit-summary pages."""

from __future__ import annotations

import math

from doe.anova import MODELS, Fit
from doe.formats import measure_label


def response_line(column: str, metrics_key: str | None) -> str:
    """What the response measures: ``Response Y2: adhered_mass_g.carried [g] (column `adhered_mass_g`).``"""
    if metrics_key is None:
        return (f"Response {measure_label(column, None)}; the results table does not record the metrics key it "
                f"was collected from.")
    return f"Response {measure_label(column, metrics_key)} (column `{column}`)."


def _p(p) -> str:
    if p is None or not math.isfinite(p):
        return ""
    return "< 0.0001" if p < 1e-4 else f"{p:.4f}"


def fixed(v: float, digits: int) -> str:
    """``v`` with ``digits`` decimals, a tie rounded half away from zero as Design-Expert prints it.

    Sums of squares and coefficients of data given to two decimals are often exact ties (the Table 7 fit's c2^2 is
    -11479/4000 = -2.86975); the float that carries one lies a few ulps either side, so plain formatting would
    print either neighbour depending on the BLAS. The value is first cut to 12 significant digits, far below any
    printed digit and far above round-off, then rounded.
    """
    from decimal import ROUND_HALF_UP, Context, Decimal

    v = float(v)
    if not math.isfinite(v) or abs(v) >= 1e15:  # no tie to resolve, and beyond a fixed-point quantum's reach
        return f"{v:.{digits}f}"
    return str(Decimal(f"{v:.12g}").quantize(Decimal(1).scaleb(-digits), rounding=ROUND_HALF_UP,
                                              context=Context(prec=40)))


def _f(v, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    s = fixed(v, digits)
    return s[1:] if s.startswith("-") and float(s) == 0 else s  # round-off below zero prints as 0, unsigned


def _F(v) -> str:
    if v is None or not math.isfinite(v):
        return ""
    return fixed(v, 2) if abs(v) >= 1 else fixed(v, 4)


def _sig(p, alpha: float) -> str:
    if p is None or not math.isfinite(p):
        return ""
    return "significant" if p < alpha else "not significant"


def _term(t: str) -> str:
    return t.replace(":", "·").replace("^2", "²")


def _equation(coef: dict[str, float], terms: list[str], response: str, digits: int) -> str:
    """The fitted polynomial, each coefficient printed as the coefficient table prints it (ties half away from 0)."""
    parts = [_f(coef["Intercept"], digits)]
    for t in terms[1:]:
        c = _f(coef[t], digits)
        parts.append(f"{'- ' + c[1:] if c.startswith('-') else '+ ' + c}·{_term(t)}")
    return f"{response} = " + " ".join(parts)


def render(fit: Fit, source: str = "") -> str:
    a = fit.anova
    L = [f"# ANOVA for the {fit.model} model of {fit.response}", ""]
    if source:
        L += [f"Data: `{source}` ({len(fit.run_ids)} runs). Type III (partial) sums of squares, coded factors.", ""]
    L += [response_line(fit.response, fit.metrics_key), ""]
    L += ["| Source | Sum of squares | df | Mean square | F-value | p-value | |", "|---|---|---|---|---|---|---|"]
    if a.get("block"):
        b = a["block"]
        L.append(f"| Block | {_f(b['ss'])} | {b['df']} | {_f(b['ms'])} | | | |")
    m = a["model"]
    L.append(f"| Model | {_f(m['ss'])} | {m['df']} | {_f(m['ms'])} | {_F(m['F'])} | {_p(m['p'])} | "
             f"{_sig(m['p'], fit.alpha)} |")
    for t in fit.terms[1:]:
        r = a[t]
        L.append(f"| {_term(t)} | {_f(r['ss'])} | {r['df']} | {_f(r['ms'])} | {_F(r['F'])} | {_p(r['p'])} | |")
    r = a["residual"]
    L.append(f"| Residual | {_f(r['ss'])} | {r['df']} | {_f(r['ms'])} | | | |")
    if a.get("lack_of_fit"):
        lof = a["lack_of_fit"]
        L.append(f"| Lack of fit | {_f(lof['ss'])} | {lof['df']} | {_f(lof['ms'])} | {_F(lof['F'])} | "
                 f"{_p(lof['p'])} | {_sig(lof['p'], fit.alpha)} |")
    if a.get("pure_error"):
        pe = a["pure_error"]
        L.append(f"| Pure error | {_f(pe['ss'])} | {pe['df']} | {_f(pe['ms'])} | | | |")
    L.append(f"| Cor total | {_f(a['total']['ss'])} | {a['total']['df']} | | | | |")
    L += ["", "## Fit statistics", "", "| | |", "|---|---|"]
    s = fit.stats
    for label, key, d in (("Std. dev.", "std_dev", 4), ("Mean", "mean", 4), ("C.V. %", "cv_pct", 2),
                          ("R²", "r2", 4), ("Adjusted R²", "adj_r2", 4), ("Predicted R²", "pred_r2", 4),
                          ("PRESS", "press", 2), ("Adeq precision", "adeq_precision", 4)):
        L.append(f"| {label} | {_f(s[key], d) or 'n/a'} |")
    L += ["", "## Coefficients in coded units", "",
          "| Term | Estimate | df | Std. error | 95 % CI low | 95 % CI high | VIF |", "|---|---|---|---|---|---|---|"]
    for t in fit.terms:
        lo, hi = fit.ci95[t]
        L.append(f"| {_term(t)} | {_f(fit.coef[t])} | 1 | {_f(fit.se[t])} | {_f(lo)} | {_f(hi)} | "
                 f"{_f(fit.vif.get(t), 4) if t in fit.vif else ''} |")
    L += ["", "## Final equations", "", "In coded factors (−1 … +1):", "",
          f"    {_equation(fit.coef, fit.terms, fit.response, 4)}", "",
          "In real units (exact midpoints):", "", f"    {_equation(fit.coef_real, fit.terms, fit.response, 4)}", ""]
    levels = ", ".join(f"{k} {lo:g}…{hi:g}" for k, (lo, hi) in fit.factors.items())
    L += [f"Factor levels (−1 … +1): {levels}."]
    if fit.fixed:
        L += ["Held fixed: " + ", ".join(f"{k} = {v:g}" for k, v in fit.fixed.items()) + "."]
    if fit.fit_summary:
        fs = fit.fit_summary
        L += ["", "## Fit summary (sequential model sums of squares)", "",
              "| Model | Sequential F | p-value | Lack-of-fit p | Adjusted R² | Predicted R² | |",
              "|---|---|---|---|---|---|---|"]
        for o in MODELS:
            row = fs["models"].get(o)
            if row is None:
                continue
            if row["aliased"]:
                L.append(f"| {o} | | | | | | aliased |")
                continue
            seq, lof = row["sequential"], row["lack_of_fit"]
            tag = "suggested" if o == fs["suggested"] else ""
            L.append(f"| {o} | {_F(seq['F'])} | {_p(seq['p'])} | {_p(lof['p']) if lof else ''} | "
                     f"{_f(row['adj_r2'])} | {_f(row['pred_r2']) or 'n/a'} | {tag} |")
    L += ["", "## Diagnostics", "",
          "| Run | Std order | Actual | Predicted | Residual | Leverage | Int. stud. resid. | Ext. stud. resid. | "
          "Cook's distance |", "|---|---|---|---|---|---|---|---|---|"]
    for i, rid in enumerate(fit.run_ids):
        L.append(f"| {rid} | {fit.std_order[i]} | {fit.observed[i]:.4g} | {_f(fit.fitted[i])} | "
                 f"{_f(fit.residual[i])} | {_f(fit.leverage[i], 3)} | {_f(fit.student_int[i], 3)} | "
                 f"{_f(fit.student_ext[i], 3)} | {_f(fit.cooks[i], 3)} |")
    if fit.predictions:
        L += ["", "## Predictions", "", f"| Point | Predicted | {100 * (1 - fit.alpha):g} % PI low | PI high | "
              "In design space |", "|---|---|---|---|---|"]
        for pr in fit.predictions:
            at = ", ".join(f"{k} = {v:g}" for k, v in pr["at"].items())
            L.append(f"| {at} | {_f(pr['predicted'])} | {_f(pr['pi_low'])} | {_f(pr['pi_high'])} | "
                     f"{'yes' if pr['in_design_space'] else '**no (extrapolation)**'} |")
    L += ["", "## Warnings", ""]
    L += [f"- **warning:** {w}" for w in fit.warnings] or ["- none"]
    if fit.notices:
        L += ["", "## Notices", ""] + [f"- {n}" for n in fit.notices]
    return "\n".join(L) + "\n"
