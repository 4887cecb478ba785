"""The report's uncertainty section from a small replicated workflow built with the stage commands on synthetic data."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from doe import design, formats
from doe.cli import cli as doe_cli
from optimize.cli import cli as opt_cli
from tests.helpers import invoke
from tests.test_optimize_replicates import _blocked_results, _fit_models, _metrics

TABLE2 = {"a1": (0.8831, 1.0549), "b1": (0.9011, 0.9745), "c1": (0.2889, 0.4877),
          "a2": (0.3048, 0.4918), "b2": (0.2378, 0.3532), "c2": (0.1322, 0.1861)}


def _report_module():
    path = Path(__file__).parents[1] / "workflow" / "report.py"
    spec = importlib.util.spec_from_file_location("workflow_report", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_uncertainty_section_of_a_replicated_build(tmp_path):
    b = tmp_path
    (b / "pb").mkdir()
    (b / "bbd").mkdir()
    pb = design.plackett_burman(formats.FactorSpace({k: formats.Factor(*v) for k, v in TABLE2.items()}),
                                replicates=2)
    x = pb.coded
    rng = np.random.default_rng(0)
    pb.responses = {"peak_resistance_N": 20 + 3 * x[:, 3] - 2 * x[:, 5] + 0.05 * x[:, 4] + rng.normal(0, 0.5, 24),
                    "adhered_mass_g": 10 + 1.5 * x[:, 5] + rng.normal(0, 0.3, 24)}
    formats.write_design(b / "pb" / "results.csv", pb)
    assert invoke(doe_cli, "doe", ["effects", str(b / "pb" / "results.csv"), "-o", str(b / "pb" / "effects.json"),
                                   "-q"])[0] == 0
    assert invoke(doe_cli, "doe", ["select", str(b / "pb" / "effects.json"), "--top", "3",
                                   "-o", str(b / "bbd" / "factors.toml"), "-q"])[0] == 0
    _blocked_results(b / "bbd" / "results.csv", noise=0.8, k=2)
    models = _fit_models(b / "bbd" / "results.csv", b / "bbd")
    for tag, path in zip(("Y1", "Y2"), models, strict=True):
        Path(path).rename(b / "bbd" / f"model_{tag}.json")
    models = [str(b / "bbd" / "model_Y1.json"), str(b / "bbd" / "model_Y2.json")]
    assert invoke(opt_cli, "optimize", [*models, "--bootstrap", "3", "-o", str(b / "optimum.json"), "-q"])[0] == 0
    sims = [_metrics(b / f"o{k}.json", 18 + k, 15.0, f"optimumr{k}") for k in (1, 2)]
    refs = [_metrics(b / f"c{k}.json", 40 + 2 * k, 25.0 - k, f"conventionalr{k}") for k in (1, 2)]
    code, _, err = invoke(opt_cli, "optimize", ["verify", str(b / "optimum.json"), *sims, "--reference", refs[0],
                                                "--reference", refs[1], "-o", str(b / "verify.json"), "-q"])
    assert code == 0, err
    text = "\n".join(_report_module().uncertainty_section(b))
    assert "the pure error of the 2 replicate blocks, 11 df" in text
    # the third factor (b2 or a1 by contribution) is not significant, and the report says so
    assert "**Selected for the BBD although not significant" in text
    assert "Blocks: 1 df" in text and "Pure error:" in text
    assert "Spread of the optimum over" in text and "whole blocks" in text
    assert "conventional − optimum" in text and "| 2 |" in text
