"""doe collect / fit / predict through the shared CLI policy: outputs, one-line errors, warnings."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from beakplanter import provenance
from doe import formats
from doe.cli import cli
from tests.helpers import invoke

DATA = Path(__file__).parent / "data"
T4 = DATA / "doe_table4.csv"
T7 = DATA / "doe_table7.csv"


def _design_only(tmp_path, src=T7) -> Path:
    d = formats.read_design(src)
    d.responses = {}
    p = tmp_path / "design.csv"
    formats.write_design(p, d)
    return p


def _metrics(tmp_path, src=T7, skip=(), run_id_in_file=True) -> list[str]:
    from dem_run.formats import Metrics, write_metrics

    d = formats.read_design(src)
    y1, y2 = d.response("Y1"), d.response("Y2")
    paths = []
    for i, rid in enumerate(d.run_ids):
        if rid in skip:
            continue
        folder = tmp_path / "run" / rid
        folder.mkdir(parents=True)
        m = Metrics(float(y1[i]), 40.0, {"contact": float(y2[i]), "layer": 1.0, "cluster": 2.0},
                    run_id=rid if run_id_in_file else None)
        p = folder / "metrics.json"
        write_metrics(p, m, provenance.make(tool="dem-run"))
        paths.append(str(p))
    return paths


def test_collect_metrics_reproduces_the_results_table(tmp_path):
    design = _design_only(tmp_path)
    out = tmp_path / "results.csv"
    code, _, err = invoke(cli, "doe", ["collect", str(design), *_metrics(tmp_path), "-o", str(out)])
    assert code == 0, err
    assert out.read_text() == T7.read_text()


def test_collect_infers_run_id_from_folder(tmp_path):
    design = _design_only(tmp_path)
    out = tmp_path / "results.csv"
    code, _, err = invoke(cli, "doe", ["collect", str(design), *_metrics(tmp_path, run_id_in_file=False),
                                       "-o", str(out)])
    assert code == 0, err
    assert formats.read_design(out).response("Y2")[16] == 16.55


def test_collect_missing_and_duplicate_runs_are_named(tmp_path):
    design = _design_only(tmp_path)
    out = tmp_path / "results.csv"
    paths = _metrics(tmp_path, skip=("bbd03", "bbd11"))
    code, _, err = invoke(cli, "doe", ["collect", str(design), *paths, "-o", str(out)])
    assert code == 1 and not out.exists()
    assert err == (f"doe: error: no results for run(s) bbd03, bbd11 of {design}; run them (or pass their files) "
                   f"and collect again\n")
    code, _, err = invoke(cli, "doe", ["collect", str(design), *paths, paths[0], "-o", str(out)])
    assert code == 1 and err.startswith("doe: error: run bbd01 has results in both") and err.count("\n") == 1


def test_collect_from_csv_and_unknown_run(tmp_path):
    design = _design_only(tmp_path, T4)
    res = tmp_path / "res.csv"
    d = formats.read_design(T4)
    with open(res, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["run_id", "peak_resistance_N", "adhered_mass_g"])
        for i, rid in enumerate(d.run_ids):
            w.writerow([rid, repr(float(d.response("Y1")[i])), repr(float(d.response("Y2")[i]))])
    out = tmp_path / "results.csv"
    code, _, err = invoke(cli, "doe", ["collect", str(design), str(res), "-o", str(out)])
    assert code == 0, err
    assert out.read_text() == T4.read_text()
    with open(res, "a", newline="") as fh:
        csv.writer(fh).writerow(["pb99", "1", "2"])
    code, _, err = invoke(cli, "doe", ["collect", str(design), str(res), "-o", str(out)])
    assert code == 1 and f"{res}: run 'pb99' is not in the design" in err


def test_fit_cli_report_plots_and_model(tmp_path):
    out = tmp_path / "model.json"
    report = tmp_path / "anova.md"
    plots = tmp_path / "plots"
    code, stdout, err = invoke(cli, "doe", ["fit", str(T7), "--response", "Y1", "--model", "auto", "-o", str(out),
                                            "--report", str(report), "--plots", str(plots),
                                            "--predict", "a2=0.30,b2=0.35,c2=0.19", "--json"])
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["metrics"]["model"] == "quadratic" and round(summary["metrics"]["adeq_precision"], 4) == 30.7602
    assert "doe: warning: peak_resistance_N: lack of fit is significant" in err
    assert "extrapolation" in err
    m = formats.read_model(out)
    assert m.model == "quadratic" and m.response == "peak_resistance_N"
    assert any("extrapolation" in w for w in m.doc["warnings"])
    assert m.doc["predictions"][0]["in_design_space"] is False
    text = report.read_text()
    for needle in ("| Model | 452.1404 | 9 | 50.2378 | 91.62 | < 0.0001 | significant |",
                   "| Lack of fit | 3.7674 | 3 | 1.2558 | 70.67 | 0.0006 | significant |",  # 75347/20000, a tie
                   "| Adeq precision | 30.7602 |", "| PRESS | 60.39 |", "- 63.2738"[2:], "**warning:** influential",
                   "| quadratic | 63.24 | < 0.0001 |"):
        assert needle in text, needle
    names = sorted(p.name for p in plots.iterdir())
    assert names == ["peak_resistance_N_cooks_distance.png", "peak_resistance_N_normal_probability.png",
                     "peak_resistance_N_residuals_vs_predicted.png", "peak_resistance_N_surface_a2_b2.png",
                     "peak_resistance_N_surface_a2_c2.png", "peak_resistance_N_surface_b2_c2.png"]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in plots.iterdir())


def test_fit_cli_errors_are_one_line(tmp_path):
    out = tmp_path / "m.json"
    code, _, err = invoke(cli, "doe", ["fit", str(T4), "--response", "Y1", "--model", "quadratic", "-o", str(out)])
    assert code == 1 and err.count("\n") == 1 and "28 terms but the design has 12 runs" in err
    assert not out.exists()
    code, _, err = invoke(cli, "doe", ["fit", str(T4), "--response", "Y9", "-o", str(out)])
    assert code == 1 and "no response column 'Y9'" in err
    code, _, err = invoke(cli, "doe", ["fit", str(T4), "--response", "Y1", "--model", "cubic", "-o", str(out)])
    assert code == 2


def test_fit_pb_linear_gives_no_replicates_notice(tmp_path):
    out = tmp_path / "m.json"
    report = tmp_path / "r.md"
    code, _, err = invoke(cli, "doe", ["fit", str(T4), "--response", "Y2", "--model", "linear", "-o", str(out),
                                       "--report", str(report), "-v"])
    assert code == 0, err
    assert "no replicated design points" in report.read_text()
    assert json.loads(out.read_text())["anova"]["lack_of_fit"] is None


def test_predict_cli(tmp_path):
    out = tmp_path / "m.json"
    assert invoke(cli, "doe", ["fit", str(T7), "--response", "Y2", "-o", str(out)])[0] == 0
    pred = tmp_path / "p.json"
    code, _, err = invoke(cli, "doe", ["predict", str(out), "--at", "a2=0.3048,b2=0.3532,c2=0.1861",
                                       "--at", "a2=0.30,b2=0.35,c2=0.19", "-o", str(pred)])
    assert code == 0, err
    rows = json.loads(pred.read_text())["predictions"]
    assert round(rows[0]["predicted"], 3) == 12.263 and rows[0]["in_design_space"]
    assert not rows[1]["in_design_space"] and "doe: warning: extrapolation" in err
    code, _, err = invoke(cli, "doe", ["predict", str(out), "--at", "a2=0.3"])
    assert code == 2


@pytest.mark.parametrize("bad", ["a2", "a2=x,b2=1"])
def test_predict_point_syntax(tmp_path, bad):
    out = tmp_path / "m.json"
    assert invoke(cli, "doe", ["fit", str(T7), "--response", "Y2", "-o", str(out)])[0] == 0
    code, _, err = invoke(cli, "doe", ["predict", str(out), "--at", bad])
    assert code == 2 and "NAME=VALUE" in err


def _write_results_csv(path, design_path, fn):
    d = formats.read_design(design_path)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["run_id", "peak_resistance_N", "adhered_mass_g"])
        for rid in d.run_ids:
            p = d.parameters(rid)
            w.writerow([rid, *fn(p)])


def test_pipeline_pb_select_bbd_fit_recovers_a_known_surface(tmp_path):
    # a known truth in real units: Y1 depends on a2, c2 (curved) and b2; Y2 on a2 and c2 only
    def truth(p):
        za = (p["a2"] - 0.3976) / 0.0942
        zb = (p["b2"] - 0.2955) / 0.0577
        zc = (p["c2"] - 0.15915) / 0.02695
        tiny = 0.01 * (p["a1"] - 0.969)
        return (repr(24 + 6 * za - 1.5 * zb - 1.4 * zc + 4 * za * za - 0.9 * za * zc + tiny),
                repr(16.8 + 3.2 * za - 1.3 * zc + 0.2 * zb))

    f = tmp_path / "factors.toml"
    f.write_text("".join(f"[factors.{k}]\nlow = {lo}\nhigh = {hi}\n" for k, (lo, hi) in {
        "a1": (0.9486, 0.9894), "b1": (0.8856, 0.99), "c1": (0.3577, 0.4189), "a2": (0.3034, 0.4918),
        "b2": (0.2378, 0.3532), "c2": (0.1322, 0.1861)}.items()))
    run = [(["pb", str(f), "--randomize", "--seed", "5", "-o", str(tmp_path / "pb.csv")])]
    for args in run:
        assert invoke(cli, "doe", args)[0] == 0
    _write_results_csv(tmp_path / "pb_res.csv", tmp_path / "pb.csv", truth)
    for args in (["collect", str(tmp_path / "pb.csv"), str(tmp_path / "pb_res.csv"), "-o", str(tmp_path / "r.csv")],
                 ["effects", str(tmp_path / "r.csv"), "-o", str(tmp_path / "e.json")],
                 ["select", str(tmp_path / "e.json"), "--top", "3", "-o", str(tmp_path / "bbd.toml")],
                 ["bbd", str(tmp_path / "bbd.toml"), "-o", str(tmp_path / "bbd.csv")]):
        code, _, err = invoke(cli, "doe", args)
        assert code == 0, (args, err)
    assert formats.read_factors(tmp_path / "bbd.toml").names == ["a2", "b2", "c2"]
    _write_results_csv(tmp_path / "bbd_res.csv", tmp_path / "bbd.csv", truth)
    code, _, err = invoke(cli, "doe", ["collect", str(tmp_path / "bbd.csv"), str(tmp_path / "bbd_res.csv"),
                                       "-o", str(tmp_path / "rb.csv")])
    assert code == 0, err
    out = tmp_path / "y1.json"
    code, _, err = invoke(cli, "doe", ["fit", str(tmp_path / "rb.csv"), "--response", "Y1", "--model", "quadratic",
                                       "-o", str(out), "--report", str(tmp_path / "y1.md")])
    assert code == 0, err
    m = formats.read_model(out)
    # the BBD uses a2 low = 0.3034 here, so coded a2 differs from the truth's; compare in real units instead
    pts = [[0.32, 0.25, 0.14], [0.45, 0.33, 0.18], [0.3976, 0.2955, 0.15915]]
    expect = [float(truth({"a2": a, "b2": b, "c2": c, "a1": 0.969})[0]) for a, b, c in pts]
    np.testing.assert_allclose(m.predict(pts), expect, atol=1e-9)
    # deterministic centre runs: pure error 0, lack of fit undefined -> a notice, not a crash
    assert m.doc["anova"]["pure_error"]["ss"] == pytest.approx(0, abs=1e-20)
    assert m.doc["anova"]["lack_of_fit"]["F"] is None
    assert any("pure error 0" in n for n in m.doc["notices"])
    assert "pure error 0" in (tmp_path / "y1.md").read_text()


# ------------------------------------------------------------------------ collect --response NAME=METRICS_KEY


def _measure_metrics(tmp_path, adhered) -> list[str]:
    """Metrics of the Table 7 runs whose adhered_mass_g holds ``adhered(i, y2)`` and whose energy_J is i / 10."""
    from dem_run.formats import Metrics, write_metrics

    d = formats.read_design(T7)
    y1, y2 = d.response("Y1"), d.response("Y2")
    paths = []
    for i, rid in enumerate(d.run_ids):
        p = tmp_path / "run" / rid / "metrics.json"
        p.parent.mkdir(parents=True)
        write_metrics(p, Metrics(float(y1[i]), 40.0, adhered(i, float(y2[i])), run_id=rid,
                                 extra={"energy_J": i / 10}), provenance.make(tool="dem-run"))
        paths.append(str(p))
    return paths


def _new_measures(i, y2):
    return {"contact": y2, "layer": 1.0, "cluster": 2.0, "carried": y2 / 2 + i / 100, "hold_load": 3.0}


def test_collect_takes_a_response_by_metrics_key_and_records_it(tmp_path):
    design = _design_only(tmp_path)
    paths = _measure_metrics(tmp_path, _new_measures)
    out = tmp_path / "results.csv"
    code, _, err = invoke(cli, "doe", ["collect", str(design), *paths, "--response", "Y2=adhered_mass_g.carried",
                                       "--response", "energy_J=energy_J", "-o", str(out)])
    assert code == 0, err
    t, ref = formats.read_design(out), formats.read_design(T7)
    assert list(t.responses) == ["peak_resistance_N", "adhered_mass_g", "energy_J"]
    np.testing.assert_array_equal(t.response("Y1"), ref.response("Y1"))  # Y1 keeps its default
    np.testing.assert_allclose(t.response("Y2"), ref.response("Y2") / 2 + np.arange(17) / 100, rtol=1e-15)
    assert t.response("energy_J")[4] == 0.4
    assert t.metrics_keys == {"peak_resistance_N": "peak_resistance_N", "adhered_mass_g": "adhered_mass_g.carried",
                              "energy_J": "energy_J"}
    side = json.loads((tmp_path / "results.csv.prov.json").read_text())
    assert side["metrics_keys"]["adhered_mass_g"] == "adhered_mass_g.carried"
    # the defaults are recorded too, and the table itself is byte for byte the Table 7 fixture
    out2 = tmp_path / "default.csv"
    assert invoke(cli, "doe", ["collect", str(design), *paths, "-o", str(out2)])[0] == 0
    assert out2.read_text() == T7.read_text()
    assert formats.read_design(out2).metrics_keys == {"peak_resistance_N": "peak_resistance_N",
                                                      "adhered_mass_g": "adhered_mass_g.contact"}


def test_collect_of_a_key_the_metrics_lack_names_the_file_the_key_and_its_keys(tmp_path):
    design = _design_only(tmp_path)
    paths = _metrics(tmp_path)  # contact, layer and cluster only
    out = tmp_path / "results.csv"
    code, _, err = invoke(cli, "doe", ["collect", str(design), *paths, "--response", "Y2=adhered_mass_g.carried",
                                       "-o", str(out)])
    assert code == 1 and not out.exists()
    assert err == (f"doe: error: {paths[0]}: no adhered_mass_g.carried in the metrics (adhered_mass_g holds contact, "
                   f"layer, cluster); collect a key the file has, or regenerate it with a 'dem-run metrics' that "
                   f"writes adhered_mass_g.carried\n")
    code, _, err = invoke(cli, "doe", ["collect", str(design), *paths, "--response", "Y2=adhered_mass_g",
                                       "-o", str(out)])
    assert code == 1 and err.count("\n") == 1
    assert "adhered_mass_g in the metrics is not a figure but holds contact, layer, cluster" in err


@pytest.mark.parametrize("value, message", [
    ("Y2", "expected NAME=METRICS_KEY"), ("Y2=adhered_mass_g..carried", "is not a metrics key"),
    ("2y=energy_J", "is not a column name"), ("Y1=energy_J", "Y1 is the column peak_resistance_N in N and energy_J "
                                                             "is in J"),
])
def test_collect_response_option_syntax(tmp_path, value, message):
    design = _design_only(tmp_path)
    code, _, err = invoke(cli, "doe", ["collect", str(design), "m.json", "--response", value, "-o", "o.csv"])
    assert code == 2 and message in err and err.count("\n") == 1


def test_fit_report_and_model_name_the_measure(tmp_path):
    design = _design_only(tmp_path)
    paths = _measure_metrics(tmp_path, _new_measures)
    res = tmp_path / "results.csv"
    assert invoke(cli, "doe", ["collect", str(design), *paths, "--response", "Y2=adhered_mass_g.carried",
                               "-o", str(res)])[0] == 0
    for tag, line in (("Y2", "Response Y2: adhered_mass_g.carried [g] (column `adhered_mass_g`)."),
                      ("Y1", "Response Y1: peak_resistance_N [N] (column `peak_resistance_N`).")):
        out, md = tmp_path / f"{tag}.json", tmp_path / f"{tag}.md"
        code, _, err = invoke(cli, "doe", ["fit", str(res), "--response", tag, "-o", str(out), "--report", str(md),
                                           "-q"])
        assert code == 0, err
        assert line in md.read_text().splitlines()
    assert formats.read_model(tmp_path / "Y2.json").doc["metrics_key"] == "adhered_mass_g.carried"
    # a table typed in by hand records no key, and the report says so
    md = tmp_path / "t7.md"
    assert invoke(cli, "doe", ["fit", str(T7), "--response", "Y2", "-o", str(tmp_path / "t7.json"), "--report",
                               str(md), "-q"])[0] == 0
    assert ("Response Y2: adhered_mass_g; the results table does not record the metrics key it was collected from."
            in md.read_text())
    assert "metrics_key" not in json.loads((tmp_path / "t7.json").read_text())
