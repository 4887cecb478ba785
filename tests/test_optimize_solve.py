"""The optimum of models, the optimum/verify files, and the Table 9 arithmetic."""

from __future__ import annotations

import json

import numpy as np
import pytest

from beakplanter.errors import InputError, SchemaError
from dem_run.formats import Metrics
from optimize import formats
from optimize.solve import ModelSet, build_desirability, resolve_name, solve, verify
from tests.naive.optimize_paper import FIXED, Y1_OBS, Y2_OBS, EquationModel, y1, y2


def paper_models(names=("peak_resistance_N", "adhered_mass_g")) -> ModelSet:
    return ModelSet([EquationModel(names[0], y1, Y1_OBS), EquationModel(names[1], y2, Y2_OBS)], ["m1", "m2"])


@pytest.fixture(scope="module")
def optimum():
    ms = paper_models()
    return solve(ms, build_desirability(ms, {"Y1": "min", "Y2": "min"}), seed=0)


def test_optimum_of_the_paper_models(optimum):
    assert optimum.D == pytest.approx(1.0)
    assert optimum.factors == pytest.approx({"a2": 0.3048, "b2": 0.3532, "c2": 0.1861}, abs=1e-7)
    assert optimum.predicted["peak_resistance_N"] == pytest.approx(15.835, abs=5e-4)
    assert optimum.predicted["adhered_mass_g"] == pytest.approx(12.263, abs=5e-4)
    assert optimum.d == pytest.approx({"peak_resistance_N": 1.0, "adhered_mass_g": 1.0})
    assert {(b["factor"], b["side"]) for b in optimum.on_boundary} == {("a2", "low"), ("b2", "high"), ("c2", "high")}
    assert optimum.plateau is not None and optimum.plateau["centroid_D"] == pytest.approx(1.0)
    assert optimum.goals["peak_resistance_N"]["low"] == 17.65 and optimum.goals["adhered_mass_g"]["high"] == 21.24
    pi = optimum.prediction_interval["peak_resistance_N"]
    assert pi["low"] < optimum.predicted["peak_resistance_N"] < pi["high"] and pi["alpha"] == 0.05
    assert optimum.parameters() == pytest.approx({**FIXED, "a2": 0.3048, "b2": 0.3532, "c2": 0.1861}, abs=1e-7)


def test_default_goals_minimise_everything():
    ms = paper_models()
    d = build_desirability(ms, {})
    assert [g.kind for g in d.goals] == ["min", "min"]


def test_aliases_work_both_ways():
    assert resolve_name("Y1", ["peak_resistance_N", "adhered_mass_g"]) == "peak_resistance_N"
    assert resolve_name("adhered_mass_g", ["Y1", "Y2"]) == "Y2"
    with pytest.raises(InputError, match=r"unknown response 'Y3'; the models give Y1, Y2"):
        resolve_name("Y3", ["Y1", "Y2"])


@pytest.mark.parametrize("goals, limits, weights, fragment", [
    ({"Y3": "min"}, {}, {}, "unknown response 'Y3'"),
    ({"Y1": "min", "peak_resistance_N": "max"}, {}, {}, "more than once"),
    ({"Y1": "min"}, {"Y2": (1.0, 2.0)}, {}, "--limits Y2=... given but Y2 has no --goal"),
    ({"Y1": "min"}, {"Y1": (30.0, 20.0)}, {}, "lower limit 30 is not below upper limit 20"),
    ({"Y1": "min"}, {}, {"Y1": -2.0}, "weight -2 must be a positive number"),
])
def test_bad_goal_settings_are_one_line_errors(goals, limits, weights, fragment):
    ms = paper_models()
    with pytest.raises(InputError) as info:
        build_desirability(ms, goals, limits, weights)
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_models_on_different_boxes_are_refused():
    other = EquationModel("adhered_mass_g", y2, Y2_OBS)
    other.factors = {**other.factors, "a2": (0.30, 0.50)}
    with pytest.raises(InputError, match="factor a2 range"):
        ModelSet([EquationModel("peak_resistance_N", y1, Y1_OBS), other], ["m1.json", "m2.json"])


def test_one_goal_only_optimises_that_response():
    ms = paper_models()
    opt = solve(ms, build_desirability(ms, {"Y2": "max"}), seed=0)
    # Y2 is linear: its maximum is the opposite corner, and Y1 is still predicted there.
    assert opt.factors == pytest.approx({"a2": 0.4918, "b2": 0.2378, "c2": 0.1322}, abs=1e-7)
    assert set(opt.predicted) == {"peak_resistance_N", "adhered_mass_g"} and set(opt.d) == {"adhered_mass_g"}


def test_optimum_file_roundtrip(tmp_path, optimum):
    path = tmp_path / "opt.json"
    formats.write_optimum(path, optimum, {"tool": "test"})
    doc = json.loads(path.read_text())
    assert doc["schema"] == "optimize.optimum/1"
    for key in ("factors", "fixed", "D", "d", "predicted", "prediction_interval", "solutions", "on_boundary"):
        assert key in doc
    assert doc["factors_coded"] == pytest.approx({"a2": -1.0, "b2": 1.0, "c2": 1.0}, abs=1e-6)
    back = formats.read_optimum(path)
    assert back.factors == optimum.factors and back.parameters() == optimum.parameters()
    assert back.solutions[0]["rank"] == 1 and back.plateau["fraction_of_box"] > 0


def test_optimum_reader_refuses_other_schemas_and_garbage(tmp_path):
    p = tmp_path / "x.json"
    p.write_text(json.dumps({"schema": "optimize.optimum/2", "factors": {"a2": 1}}))
    with pytest.raises(SchemaError, match="optimize.optimum/2"):
        formats.read_optimum(p)
    p.write_text(json.dumps({"schema": "optimize.optimum/1", "factors": {"a2": "x"}, "predicted": {}}))
    with pytest.raises(InputError, match="non-numeric"):
        formats.read_optimum(p)
    with pytest.raises(InputError, match="no such optimum file"):
        formats.read_optimum(tmp_path / "none.json")


def test_verification_reproduces_table9_arithmetic(tmp_path):
    # The paper's Table 9 and Fig. 11 figures: predicted 16.14 / 12.40, DEM 18.70 / 14.98, conventional 47.30 / 25.20.
    opt = formats.Optimum(factors={"a2": 0.30, "b2": 0.35, "c2": 0.19}, fixed={}, D=0.893, d={},
                          predicted={"Y1": 16.14, "Y2": 12.40},
                          prediction_interval={"Y1": {"low": 14.0, "high": 18.0, "alpha": 0.05}})
    sim = Metrics(18.70, 80.0, {"contact": 14.98, "layer": 20.0, "cluster": 15.5}, run_id="opt")
    ref = Metrics(47.30, 90.0, {"contact": 25.20, "layer": 30.0, "cluster": 26.0}, run_id="conv")
    ver = verify(opt, sim, "sim.json", ref, "ref.json")
    rows = {r.response: r for r in ver.rows}
    assert round(rows["Y1"].relative_error_pct, 2) == 15.86 and round(rows["Y2"].relative_error_pct, 2) == 20.81
    assert round(rows["Y1"].reduction_pct, 2) == 60.47 and round(rows["Y2"].reduction_pct, 2) == 40.56
    assert rows["Y1"].within_pi is False and rows["Y2"].within_pi is None
    path = tmp_path / "v.json"
    formats.write_verify(path, ver, {"tool": "test"})
    back = formats.read_verify(path)
    assert {r.response: r.simulated for r in back.rows} == {"Y1": 18.70, "Y2": 14.98}
    assert back.run_id == "opt" and back.reference_run_id == "conv"


def test_verification_names_a_missing_metric():
    opt = formats.Optimum(factors={"a2": 0.3}, fixed={}, D=1.0, d={}, predicted={"draft_N": 1.0})
    sim = Metrics(18.70, 80.0, {"contact": 14.98})
    with pytest.raises(InputError, match="sim.json: no figure for response 'draft_N'"):
        verify(opt, sim, "sim.json")


def test_adhered_mass_definition_can_be_chosen():
    opt = formats.Optimum(factors={"a2": 0.3}, fixed={}, D=1.0, d={}, predicted={"adhered_mass_layer_g": 10.0})
    ver = verify(opt, Metrics(1.0, 1.0, {"contact": 5.0, "layer": 12.0}), "m")
    assert ver.rows[0].simulated == 12.0 and np.isclose(ver.rows[0].relative_error_pct, 20.0)


def test_verification_reads_the_metrics_key_the_model_was_fitted_on():
    """A model of Y2 = adhered_mass_g.carried (doe collect --response) is verified against that figure."""
    opt = formats.Optimum(factors={"a2": 0.3}, fixed={}, D=1.0, d={}, predicted={"adhered_mass_g": 10.0},
                          models=[{"path": "y2.json", "response": "adhered_mass_g",
                                   "metrics_key": "adhered_mass_g.carried"}])
    sim = Metrics(1.0, 1.0, {"contact": 5.0, "layer": 12.0, "carried": 8.0}, run_id="opt")
    ref = Metrics(1.0, 1.0, {"contact": 9.0, "layer": 12.0, "carried": 16.0}, run_id="conv")
    row = verify(opt, sim, "m.json", ref, "r.json").rows[0]
    assert row.simulated == 8.0 and row.reference == 16.0 and row.reduction_pct == 50.0
    with pytest.raises(InputError, match=r"^m.json: no adhered_mass_g.carried in the metrics \(adhered_mass_g holds "
                                         r"contact, layer\)"):
        verify(opt, Metrics(1.0, 1.0, {"contact": 5.0, "layer": 12.0}), "m.json")
