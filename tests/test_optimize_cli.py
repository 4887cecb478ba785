"""The optimize commands end to end, on doe.model/1 files fitted to the paper's Table 7."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dem_run.formats import Metrics, write_metrics
from doe.formats import read_model
from optimize import formats
from optimize.cli import cli
from tests.helpers import invoke

TABLE7 = "tests/data/doe_table7.csv"
CORNER = {"a2": 0.3048, "b2": 0.3532, "c2": 0.1861}


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """The two models 'doe fit' writes from the paper's Table 7 (eq. 3 quadratic, eq. 4 linear)."""
    from doe.cli import cli as doe_cli

    d = tmp_path_factory.mktemp("models")
    p1, p2 = d / "y1.json", d / "y2.json"
    for resp, model, path in (("Y1", "quadratic", p1), ("Y2", "linear", p2)):
        code, _, stderr = invoke(doe_cli, "doe", ["fit", TABLE7, "--response", resp, "--model", model,
                                                  "-o", str(path), "-q"])
        assert code == 0, stderr
    return str(p1), str(p2)


@pytest.fixture(scope="module")
def optimum_file(models, tmp_path_factory):
    out = tmp_path_factory.mktemp("opt") / "optimum.json"
    code, stdout, stderr = invoke(cli, "optimize", [*models, "--goal", "Y1=min", "--goal", "Y2=min",
                                                    "-o", str(out), "--json"])
    assert code == 0, stderr
    return out, json.loads(stdout), stderr


def test_optimum_of_the_fitted_models(optimum_file, models):
    out, summary, stderr = optimum_file
    assert stderr == ("optimize: warning: the optimum lies on the design-box boundary (a2 low, b2 high, c2 high): "
                      "the models are not valid beyond it\n")
    assert summary["status"] == "ok" and summary["outputs"] == [str(out)]
    assert summary["metrics"]["D"] == pytest.approx(1.0)
    assert sorted(summary["metrics"]["on_boundary"]) == ["a2=low", "b2=high", "c2=high"]
    opt = formats.read_optimum(out)
    assert opt.factors == pytest.approx(CORNER, abs=1e-7)
    assert opt.predicted["peak_resistance_N"] == pytest.approx(15.835, abs=1e-3)
    assert opt.predicted["adhered_mass_g"] == pytest.approx(12.263, abs=1e-3)
    assert opt.parameters() == pytest.approx({"a1": 0.969, "b1": 0.9378, "c1": 0.3883, **CORNER}, abs=1e-7)
    # The interval is the model's own prediction interval at the optimum.
    m1 = read_model(models[0])
    lo, hi = m1.prediction_interval(np.array([[CORNER["a2"], CORNER["b2"], CORNER["c2"]]]))
    pi = opt.prediction_interval["peak_resistance_N"]
    assert pi["low"] == pytest.approx(float(lo[0]), abs=1e-6) and pi["high"] == pytest.approx(float(hi[0]), abs=1e-6)
    assert pi["low"] < opt.predicted["peak_resistance_N"] < pi["high"]
    assert opt.plateau is not None and 0 < opt.plateau["fraction_of_box"] < 1e-3
    assert opt.provenance["inputs"][0]["sha256"]


def test_explicit_solve_and_leading_flags_give_the_same_optimum(optimum_file, models, tmp_path):
    ref = formats.read_optimum(optimum_file[0])
    for args in (["solve", *models], ["-q", *models], ["-v", "solve", *models], ["--json", *models]):
        out = tmp_path / "o.json"
        code, _, stderr = invoke(cli, "optimize", [*args, "-o", str(out), "--starts", "4"])
        assert code == 0, stderr
        assert formats.read_optimum(out).factors == pytest.approx(ref.factors, abs=1e-9)


@pytest.mark.parametrize("args, code, line", [
    (["--limits", "Y1=30:20"], 1,
     "optimize: error: peak_resistance_N: lower limit 30 is not below upper limit 20; "
     "give --limits peak_resistance_N=L:U with L < U\n"),
    (["--goal", "Y3=min"], 1,
     "optimize: error: unknown response 'Y3'; the models give peak_resistance_N, adhered_mass_g "
     "(Y1/Y2 are aliases of peak_resistance_N/adhered_mass_g)\n"),
    (["--goal", "Y1=max", "--limits", "Y1=40:50"], 1,
     "optimize: error: no factor setting in the design box gives D > 0 for peak_resistance_N (max within 40..50); "
     "widen --limits or change the goals\n"),
    (["--goal", "Y1=target:40"], 1,
     "optimize: error: peak_resistance_N: target 40 is not strictly inside the limits [17.65, 35.11]; "
     "move the target or widen --limits peak_resistance_N=L:U\n"),
])
def test_bad_goals_are_one_line_errors(models, tmp_path, args, code, line):
    out = tmp_path / "o.json"
    got, _, stderr = invoke(cli, "optimize", [*models, *args, "-o", str(out)])
    assert got == code and stderr == line
    assert not out.exists()


@pytest.mark.parametrize("args, fragment", [
    (["--goal", "Y1=smallest"], "goal must be min, max, target:T or range"),
    (["--limits", "Y1=20"], "is not NAME=L:U"),
    (["--limits", "Y1=a:b"], "'a' is not a number"),
    (["--weight", "Y1"], "is not NAME=VALUE"),
    (["--goal", "Y1=min", "--goal", "Y1=max"], "more than one --goal"),
])
def test_malformed_options_are_usage_errors(models, tmp_path, args, fragment):
    got, _, stderr = invoke(cli, "optimize", [*models, *args, "-o", str(tmp_path / "o.json")])
    assert got == 2 and stderr.count("\n") == 1 and fragment in stderr


def test_missing_model_is_one_line_error(tmp_path):
    got, _, stderr = invoke(cli, "optimize", [str(tmp_path / "none.json"), "-o", str(tmp_path / "o.json")])
    assert got == 1 and stderr.count("\n") == 1 and "none.json: no such file" in stderr


def test_help_lists_the_subcommands():
    got, stdout, _ = invoke(cli, "optimize", ["--help"])
    assert got == 0 and all(c in stdout for c in ("solve", "pareto", "verify"))
    got, stdout, _ = invoke(cli, "optimize", ["solve", "--help"])
    assert got == 0 and "--goal" in stdout


def test_pareto_front_csv_and_plot(models, tmp_path):
    csv_path, png = tmp_path / "front.csv", tmp_path / "front.png"
    got, _, stderr = invoke(cli, "optimize", ["pareto", *models, "-o", str(csv_path), "--plot", str(png),
                                              "--points", "20"])
    assert got == 0, stderr
    header, rows = formats.read_front_csv(csv_path)
    assert header == ["a2", "b2", "c2", "peak_resistance_N", "adhered_mass_g", "desirability", "refined"]
    assert len(rows) >= 20
    assert np.all(np.diff(rows[:, 3]) > 0) and np.all(np.diff(rows[:, 4]) < 0)
    assert rows[:, 5].max() == pytest.approx(1.0)  # the front passes through the D = 1 plateau
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_pareto_refuses_a_target_goal(models, tmp_path):
    got, _, stderr = invoke(cli, "optimize", ["pareto", *models, "--goal", "Y1=target:20",
                                              "-o", str(tmp_path / "f.csv")])
    assert got == 1 and "needs a min or max goal" in stderr


def test_verify_against_a_simulation_and_a_reference(optimum_file, tmp_path):
    opt_path = optimum_file[0]
    opt = formats.read_optimum(opt_path)
    sim, ref, out = tmp_path / "sim.json", tmp_path / "conv.json", tmp_path / "verify.json"
    write_metrics(sim, Metrics(18.70, 80.0, {"contact": 14.98, "layer": 16.0, "cluster": 15.0}, run_id="opt"), {})
    write_metrics(ref, Metrics(47.30, 80.0, {"contact": 25.20, "layer": 26.0, "cluster": 25.0}, run_id="conv"), {})
    got, stdout, stderr = invoke(cli, "optimize", ["verify", str(opt_path), str(sim), "--reference", str(ref),
                                                   "-o", str(out), "--json"])
    assert got == 0, stderr
    ver = {r.response: r for r in formats.read_verify(out).rows}
    p1 = opt.predicted["peak_resistance_N"]
    assert ver["peak_resistance_N"].relative_error_pct == pytest.approx(abs(18.70 - p1) / p1 * 100)
    assert ver["peak_resistance_N"].reduction_pct == pytest.approx((47.30 - 18.70) / 47.30 * 100)
    assert ver["adhered_mass_g"].reduction_pct == pytest.approx((25.20 - 14.98) / 25.20 * 100)
    # the 95 % prediction intervals at the optimum, from statsmodels' OLS of Table 7 in real units (the same eq. 3
    # quadratic and eq. 4 linear model): Table 9's DEM values lie just above both (docs/optimize.md)
    for resp, sim_value in (("peak_resistance_N", 18.70), ("adhered_mass_g", 14.98)):
        lo, hi = _statsmodels_pi(resp, opt.factors)
        assert ver[resp].pi_low == pytest.approx(lo, rel=1e-9) and ver[resp].pi_high == pytest.approx(hi, rel=1e-9)
        assert hi < sim_value and ver[resp].within_pi is False
    assert json.loads(stdout)["metrics"]["reduction_pct_peak_resistance_N"] == pytest.approx(60.465, abs=1e-3)


def _statsmodels_pi(response: str, at: dict, alpha: float = 0.05) -> tuple[float, float]:
    """Prediction interval of Table 7's model of ``response`` at the point ``at`` by statsmodels' get_prediction."""
    import pandas as pd
    import statsmodels.formula.api as smf

    data = pd.read_csv(TABLE7)
    rhs = ("a2 + b2 + c2 + a2:b2 + a2:c2 + b2:c2 + I(a2**2) + I(b2**2) + I(c2**2)"
           if response == "peak_resistance_N" else "a2 + b2 + c2")
    fit = smf.ols(f"{response} ~ {rhs}", data=data).fit()
    frame = fit.get_prediction(pd.DataFrame({k: [v] for k, v in at.items()})).summary_frame(alpha=alpha)
    return float(frame["obs_ci_lower"].iloc[0]), float(frame["obs_ci_upper"].iloc[0])


def test_verify_wrong_file_kind_is_one_line_error(optimum_file, tmp_path):
    got, _, stderr = invoke(cli, "optimize", ["verify", str(optimum_file[0]), str(optimum_file[0]),
                                              "-o", str(tmp_path / "v.json")])
    assert got == 1 and stderr.count("\n") == 1 and "'optimize.optimum/1' is not 'dem_run.metrics/1'" in stderr


def test_six_factor_screening_models(tmp_path):
    # The PB models (Table 4, linear in all six Gaussian parameters): a large D = 1 plateau in 6-D.
    from doe.cli import cli as doe_cli

    paths = []
    for resp in ("Y1", "Y2"):
        p = tmp_path / f"{resp}.json"
        code, _, stderr = invoke(doe_cli, "doe", ["fit", "tests/data/doe_table4.csv", "--response", resp,
                                                  "--model", "linear", "-o", str(p), "-q"])
        assert code == 0, stderr
        paths.append(str(p))
    out = tmp_path / "o.json"
    code, _, stderr = invoke(cli, "optimize", [*paths, "-o", str(out), "--starts", "8"])
    assert code == 0, stderr
    assert "kept growing" not in stderr
    opt = formats.read_optimum(out)
    assert list(opt.factors) == ["a1", "b1", "c1", "a2", "b2", "c2"] and opt.D == pytest.approx(1.0)
    assert 0 < opt.plateau["fraction_of_box"] < 0.05
