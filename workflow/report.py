"""Write the workflow's report (build/<preset>-s<seed>/report.md) from this run's files, beside the paper's values.

Usage (the Makefile calls it):
    python workflow/report.py build BUILD_DIR --preset NAME --seed N -o report.md
    python workflow/report.py headline BUILD_DIR/verify.json

Every number in our columns is read from this run's files through the stages' own readers; the "paper" columns
are the values printed in paper/000_fb58c28e78d9a363.txt, quoted for comparison only. A missing input is an
error (exit 1), never a placeholder.
"""

from __future__ import annotations

import datetime as _dt
import html
import json
import os
import sys
from pathlib import Path

import click

from beakplanter import __version__
from beakplanter import cli as opts
from beakplanter.atomic import atomic_open
from beakplanter.errors import InputError

# The paper's printed values (Tables 1, 2, 5, 8, 9 and Fig. 11), for the side-by-side columns.
PAPER_TABLE1 = {
    "S1": {"a1": 0.9851, "b1": 0.9078, "c1": 0.4116, "a2": 0.30348, "b2": 0.2880, "c2": 0.1851, "r2": 0.9854,
           "rmse": 0.0241},
    "S2": {"a1": 0.9894, "b1": 0.9900, "c1": 0.3577, "a2": 0.3574, "b2": 0.3532, "c2": 0.1847, "r2": 0.9908,
           "rmse": 0.0192},
    "S3": {"a1": 0.9722, "b1": 0.9272, "c1": 0.3673, "a2": 0.4918, "b2": 0.3462, "c2": 0.1861, "r2": 0.9727,
           "rmse": 0.0336},
    "S4": {"a1": 0.9486, "b1": 0.8856, "c1": 0.4189, "a2": 0.3559, "b2": 0.2378, "c2": 0.1322, "r2": 0.9506,
           "rmse": 0.0445},
}
PAPER_TABLE2 = {"a1": (0.9486, 0.9894), "b1": (0.8856, 0.9900), "c1": (0.3577, 0.4189), "a2": (0.3034, 0.4918),
                "b2": (0.2378, 0.3532), "c2": (0.1322, 0.1861)}
PAPER_TABLE5 = {  # factor: (effect Y1 [N], contribution Y1 [%], effect Y2 [g], contribution Y2 [%])
    "a1": (0.94, 2.97, 1.30, 5.59), "b1": (0.17, 0.10, 0.80, 2.12), "c1": (-0.60, 1.21, -0.87, 2.48),
    "a2": (4.02, 54.83, 1.97, 12.79), "b2": (2.00, 13.50, 1.23, 5.03), "c2": (-2.84, 27.38, -4.67, 72.00),
}
PAPER_TABLE8 = {
    "peak_resistance_N": {"r2": 0.9916, "adj_r2": 0.9808, "pred_r2": 0.8676, "adeq_precision": 30.7602,
                          "press": 60.39, "model_F": 91.62},
    "adhered_mass_g": {"r2": 0.9343, "adj_r2": 0.9192, "pred_r2": 0.8665, "adeq_precision": 25.7831,
                       "press": 13.76, "model_F": 61.64},
}
PAPER_OPTIMUM = {"a2": 0.30, "b2": 0.35, "c2": 0.19, "D": 0.893, "Y1": 16.14, "Y2": 12.40}
PAPER_TABLE9 = {"peak_resistance_N": (16.14, 18.70, 15.86), "adhered_mass_g": (12.40, 14.98, 20.81)}
PAPER_FIG11 = {"conventional": (47.30, 25.20), "optimum": (18.70, 14.98)}
RESPONSES = {"peak_resistance_N": "Y1, peak penetration resistance [N]", "adhered_mass_g": "Y2, adhered soil mass [g]"}


def _need(path: Path) -> Path:
    if not path.exists():
        raise InputError(f"{path}: missing; run 'make B={path.parent}' to build it before the report")
    return path


def _f(v, digits: int = 4) -> str:
    if v is None:
        return "n/a"
    try:
        v = float(v)
    except (TypeError, ValueError):
        return str(v)
    if v != v:
        return "n/a"
    return f"{v:.{digits}f}"


def _p(v) -> str:
    if v is None:
        return "n/a"
    return "< 0.0001" if float(v) < 1e-4 else f"{float(v):.4f}"


def _table(header: list[str], rows: list[list]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return out + [""]


def _rel(ours: float, paper: float) -> str:
    return f"{100.0 * (ours - paper) / paper:+.1f} %" if paper else "n/a"


def response_status_lines(models: dict, opt, designs: dict | None = None) -> list[str]:
    """What the study can and cannot say: a response the same in every run of a design (``designs``: name ->
    responses by column; the Box–Behnken models' observations when not given) is stated "not resolved", with what
    ``optimize`` recorded about leaving it out of D, and fitting with ``doe fit --allow-constant`` is stated
    whenever it was used, so that a D of 1 made of one response never passes for a result."""
    if designs is None:
        designs = {"Box–Behnken": {resp: m.observed for resp, m in models.items()}}
    out = []
    for resp in dict.fromkeys(r for d in designs.values() for r in d):
        flat = [(name, [float(v) for v in d[resp]]) for name, d in designs.items() if resp in d]
        flat = [(name, y) for name, y in flat if y and max(y) == min(y)]
        if not flat:
            continue
        runs = "; ".join(f"{y[0]:g} in every one of the {len(y)} {name} runs" for name, y in flat)
        why = (opt.dropped_from_D.get(resp) or {}).get("note") or "it was left out of D"
        out.append(f"**{RESPONSES.get(resp, resp)}: not resolved** — {runs}; the optimum says nothing about it "
                   f"({why}).")
    for resp, info in opt.dropped_from_D.items():
        if resp not in models:
            out.append(f"**{RESPONSES.get(resp, resp)}: left out of D** — {info.get('note', info.get('reason'))}.")
    allowed = [resp for resp, m in models.items() if "--allow-constant" in (m.provenance.get("argv") or [])]
    if allowed:
        out.append("Models fitted with `doe fit --allow-constant` (" + ", ".join(allowed) + "): a response that "
                   "is the same in every run becomes a constant model and is left out of D instead of stopping "
                   "the workflow.")
    return [line for text in out for line in (text, "")]


def build_report(b: Path, preset: str, seed: int) -> str:
    from beakfit.formats import read_fit
    from dem_run.formats import read_metrics
    from doe.formats import read_design, read_effects, read_factors, read_model
    from optimize.formats import read_optimum

    lines: list[str] = [f"# beakplanter workflow report — preset `{preset}`, seed {seed}", ""]
    lines += [f"Made by beakplanter {__version__} on {_dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat()} "
              f"from the files in `{b}`. Our columns come from this run; the paper columns quote "
              f"`paper/000_fb58c28e78d9a363.txt` for comparison. Differences are expected: the soil bin, particle "
              f"count, speed and depth of the paper are partly unknown, and the `{preset}` preset is a measured "
              f"trade of accuracy for speed (see docs/dem_run.md).", ""]

    # -- Table 1 analog ------------------------------------------------------------------------------------------
    fits = {p.stem: read_fit(p) for p in sorted((b / "fit").glob("*.json"))}
    if not fits:
        raise InputError(f"{b / 'fit'}: no fit files; run 'make B={b}'")
    lines += ["## 1. Beak profiles (Table 1)", ""]
    rows = []
    for name, fit in fits.items():
        par = fit.parameters()
        paper = PAPER_TABLE1.get(name, {})
        rows.append([name] + [f"{_f(par.get(k))} ({_f(paper.get(k)) if paper else '–'})"
                              for k in ("a1", "b1", "c1", "a2", "b2", "c2")]
                    + [f"{_f(fit.r2)} ({_f(paper.get('r2')) if paper else '–'})",
                       f"{_f(fit.rmse)} ({_f(paper.get('rmse')) if paper else '–'})", _f(fit.rmse_n)])
    lines += ["Fitted Gaussian terms, ours (paper). The default photos are synthetic renders of the paper's Table 1 "
              "profiles, so our parameters should match the paper's closely; the paper's R² and RMSE are not "
              "mutually consistent for 100 points, so ours differ (docs/beakfit.md).", ""]
    lines += _table(["beak", "a1", "b1", "c1", "a2", "b2", "c2", "R²", "RMSE √(SSE/(n−m))", "√(SSE/n)"], rows)

    # -- Table 2 ---------------------------------------------------------------------------------------------------
    space = read_factors(_need(b / "pb" / "factors.toml"))
    lines += ["## 2. Plackett–Burman factor levels (Table 2)", ""]
    lines += _table(["factor", "low", "high", "paper low", "paper high"],
                    [[n, _f(lo), _f(hi), _f(PAPER_TABLE2.get(n, (None, None))[0]),
                      _f(PAPER_TABLE2.get(n, (None, None))[1])] for n, (lo, hi) in space.levels.items()])

    # -- Table 4 / 5 -----------------------------------------------------------------------------------------------
    pb = read_design(_need(b / "pb" / "results.csv"))
    lines += ["## 3. Plackett–Burman runs (Table 4)", ""]
    rows = []
    for i, rid in enumerate(pb.run_ids):
        rows.append([rid] + [f"{pb.coded[i, j]:+.0f}" for j in range(len(pb.names))]
                    + [_f(pb.responses["peak_resistance_N"][i], 2), _f(pb.responses["adhered_mass_g"][i], 2)])
    lines += _table(["run"] + pb.names + ["Y1 [N]", "Y2 [g]"], rows)
    y1, y2 = pb.responses["peak_resistance_N"], pb.responses["adhered_mass_g"]
    lines += [f"Range: Y1 {y1.min():.2f}–{y1.max():.2f} N (paper 25.21–34.12 N); "
              f"Y2 {y2.min():.2f}–{y2.max():.2f} g (paper 12.40–21.80 g).", ""]

    eff = read_effects(_need(b / "pb" / "effects.json"))
    lines += ["## 4. Main effects and contributions (Table 5, Fig. 7)", ""]
    rows = []
    r1, r2 = eff["responses"]["peak_resistance_N"]["factors"], eff["responses"]["adhered_mass_g"]["factors"]
    for n in r1:
        paper = PAPER_TABLE5.get(n, (None,) * 4)
        rows.append([n, f"{_f(r1[n]['effect'], 2)} ({_f(paper[0], 2)})",
                     f"{_f(r1[n]['contribution_pct'], 2)} ({_f(paper[1], 2)})",
                     f"{_f(r2[n]['effect'], 2)} ({_f(paper[2], 2)})",
                     f"{_f(r2[n]['contribution_pct'], 2)} ({_f(paper[3], 2)})"])
    lines += _table(["factor", "effect Y1 [N]", "contribution Y1 [%]", "effect Y2 [g]", "contribution Y2 [%]"],
                    rows)
    selected = read_factors(_need(b / "bbd" / "factors.toml"))
    lines += [f"Selected for the Box–Behnken design: {', '.join(selected.names)} (paper: a2, b2, c2); fixed: "
              + ", ".join(f"{k} = {_f(v)}" for k, v in selected.fixed.items()) + ".", "",
              "![Pareto chart of standardized effects](pb/effects.png)", ""]

    # -- Table 7 / 8 / eqs 3-4 ---------------------------------------------------------------------------------------
    bbd = read_design(_need(b / "bbd" / "results.csv"))
    lines += ["## 5. Box–Behnken runs (Table 7)", ""]
    rows = [[rid, bbd.std_order[i]] + [f"{bbd.coded[i, j]:+.0f}" for j in range(len(bbd.names))]
            + [_f(bbd.responses["peak_resistance_N"][i], 2), _f(bbd.responses["adhered_mass_g"][i], 2)]
            for i, rid in enumerate(bbd.run_ids)]
    lines += _table(["run", "std order"] + bbd.names + ["Y1 [N]", "Y2 [g]"], rows)

    lines += ["## 6. ANOVA of the response models (Table 8)", ""]
    models = {}
    for tag in ("Y1", "Y2"):
        m = read_model(_need(b / "bbd" / f"model_{tag}.json"))
        models[m.response] = m
    rows = []
    for resp, m in models.items():
        doc, paper = m.doc, PAPER_TABLE8.get(resp, {})
        anova = doc.get("anova", {})
        rows.append([RESPONSES.get(resp, resp), m.model,
                     f"{_f(anova.get('model', {}).get('F'), 2)} ({_f(paper.get('model_F'), 2)})",
                     _p(anova.get("model", {}).get("p")),
                     _p(anova.get("lack_of_fit", {}).get("p")),
                     f"{_f(doc.get('r2'))} ({_f(paper.get('r2'))})",
                     f"{_f(doc.get('adj_r2'))} ({_f(paper.get('adj_r2'))})",
                     f"{_f(doc.get('pred_r2'))} ({_f(paper.get('pred_r2'))})",
                     f"{_f(doc.get('adeq_precision'))} ({_f(paper.get('adeq_precision'))})",
                     f"{_f(doc.get('press'), 2)} ({_f(paper.get('press'), 2)})"])
    lines += _table(["response", "model", "model F (paper)", "model p", "lack-of-fit p", "R²", "adj. R²",
                     "pred. R²", "adeq. precision", "PRESS"], rows)
    for resp, m in models.items():
        lines += [f"Term p-values for {resp}: " + ", ".join(
            f"{t} {_p(v.get('p'))}" for t, v in m.doc.get("anova", {}).items()
            if t not in ("model", "residual", "lack_of_fit", "pure_error", "total")) + ".", ""]
        warnings = m.doc.get("warnings") or []
        if warnings:
            lines += [f"Warnings for {resp}:", ""] + [f"- {w}" for w in warnings] + [""]
        eq = " ".join(f"{'+' if v >= 0 else '−'} {abs(v):.3f}{'' if t == 'Intercept' else '·' + t}"
                      for t, v in m.coef_real.items())
        lines += [f"Real-unit equation (eqs. 3–4): {resp} = {eq.lstrip('+ ')}", ""]
    lines += ["Full ANOVA tables: [Y1](bbd/anova_Y1.md), [Y2](bbd/anova_Y2.md); diagnostics and response surfaces "
              "in `bbd/plots_Y1/`, `bbd/plots_Y2/` (Figs. 8–9).", ""]

    # -- optimum, Table 9, Fig. 11 ---------------------------------------------------------------------------------
    opt = read_optimum(_need(b / "optimum.json"))
    lines += ["## 7. Desirability optimum (eqs. 5–6)", ""]
    rows = [[k, _f(v), _f(PAPER_OPTIMUM.get(k), 2)] for k, v in opt.factors.items()]
    rows.append(["D", _f(opt.D, 3), _f(PAPER_OPTIMUM["D"], 3)])
    for resp, v in opt.predicted.items():
        rows.append([f"predicted {resp}", _f(v, 3),
                     _f(PAPER_OPTIMUM["Y1" if resp == "peak_resistance_N" else "Y2"], 2)])
    lines += _table(["", "ours", "paper"], rows)
    lines += response_status_lines(models, opt, {"Plackett–Burman": pb.responses, "Box–Behnken": bbd.responses})
    if opt.on_boundary:
        lines += ["On the boundary of the design space: "
                  + ", ".join(f"{d.get('factor')} ({d.get('side')})" for d in opt.on_boundary)
                  + " — the models are not valid beyond it.", ""]
    if opt.plateau:
        lines += [f"D reaches its maximum on a plateau, not a point: {json.dumps(opt.plateau)}", ""]
    lines += ["The paper's D = 0.893 cannot come from a minimize-both desirability of its own equations "
              "(docs/optimize.md).", "", "![Pareto front](front.png)", ""]

    ver = json.loads(_need(b / "verify.json").read_text())
    lines += ["## 8. Verification run (Table 9)", ""]
    rows = []
    for resp, r in ver["responses"].items():
        paper = PAPER_TABLE9.get(resp, (None,) * 3)
        rows.append([RESPONSES.get(resp, resp), f"{_f(r['predicted'], 2)} ({_f(paper[0], 2)})",
                     f"{_f(r['simulated'], 2)} ({_f(paper[1], 2)})",
                     f"{_f(r['relative_error_pct'], 2)} ({_f(paper[2], 2)})",
                     "yes" if r.get("within_pi") else ("no" if r.get("within_pi") is False else "n/a")])
    lines += _table(["response", "predicted (paper)", "DEM (paper)", "relative error % (paper)",
                     "inside 95 % PI"], rows)

    lines += ["## 9. Planters compared (Figs. 10–11)", ""]
    rows, wall, steps = [], 0.0, 0.0
    for case_dir in sorted((b / "compare").iterdir()):
        m = read_metrics(_need(case_dir / "metrics.json"))
        paper = PAPER_FIG11.get(case_dir.name)
        rows.append([case_dir.name, _f(m.peak_resistance_N, 2), _f(m.depth_at_peak_mm, 1),
                     _f(m.adhered_mass_g.get("contact"), 2), _f(m.adhered_mass_g.get("layer"), 2),
                     _f(m.adhered_mass_g.get("cluster"), 2),
                     f"{paper[0]:.2f} / {paper[1]:.2f}" if paper else "–"])
    lines += _table(["planter", "peak [N]", "depth at peak [mm]", "adhered contact [g]", "layer [g]",
                     "cluster [g]", "paper peak / adhered"], rows)
    paper_reduction = {"peak_resistance_N": "60.47", "adhered_mass_g": "40.56"}
    reductions = [f"{resp}: {_f(r.get('reduction_pct'), 2)} % (paper {paper_reduction.get(resp, '–')} %)"
                  for resp, r in ver["responses"].items() if r.get("reduction_pct") is not None]
    if reductions:
        lines += ["Reduction of the optimum against the conventional planter: " + "; ".join(reductions) + ".", ""]

    # -- cost ------------------------------------------------------------------------------------------------------
    for metrics_path in list(b.glob("*/run/*/metrics.json")) + list(b.glob("compare/*/metrics.json")):
        m = read_metrics(metrics_path)
        wall += float(m.extra.get("wall_time_s", 0.0) or 0.0)
        steps += 1
    lines += ["## 10. Run settings and cost", "",
              f"- DEM preset `{preset}`, seed {seed}; {int(steps)} penetration runs, {wall:.0f} s of DEM wall time "
              f"in total (summed over runs; runs in parallel overlap).", ""]
    return "\n".join(lines) + "\n"


@click.group()
def cli():
    """Workflow report helpers."""


@cli.command()
@click.argument("build_dir", type=click.Path(file_okay=False, exists=True))
@click.option("--preset", required=True)
@click.option("--seed", type=int, required=True)
@opts.out_opt()
def build(build_dir, preset, seed, out):
    """Write the markdown report (and an HTML rendering beside it)."""
    text = build_report(Path(build_dir), preset, seed)
    with atomic_open(out) as fh:
        fh.write(text)
    html_path = os.path.splitext(out)[0] + ".html"
    with atomic_open(html_path) as fh:
        fh.write("<!doctype html><meta charset='utf-8'><title>beakplanter report</title><pre>"
                 + html.escape(text) + "</pre>\n")


@cli.command()
@click.argument("verify_json", type=click.Path(dir_okay=False, exists=True))
def headline(verify_json):
    """Print the headline numbers: conventional vs optimum and the reductions."""
    ver = json.loads(Path(verify_json).read_text())
    report = Path(verify_json).parent / "report.md"
    click.echo(f"report: {report}")
    for resp, r in ver["responses"].items():
        click.echo(f"  {resp}: conventional {_f(r.get('reference'), 2)}, optimum {_f(r['simulated'], 2)} "
                   f"(predicted {_f(r['predicted'], 2)}), reduction "
                   + ("n/a" if r.get("reduction_pct") is None else f"{_f(r['reduction_pct'], 1)} %"))


if __name__ == "__main__":
    sys.exit(opts.run(cli, "report"))
