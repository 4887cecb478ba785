"""Replicated designs in blocks: the tables, the offset labels, effects from pure error, the blocked ANOVA.

The blocked fit is checked against an independent computation: statsmodels OLS with sum-coded block dummies
(block SS first in a sequential ANOVA, Type III term SS) and a cell-means model with the blocks for the pure error
and the lack of fit.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import statsmodels.formula.api as smf
from scipy import stats
from statsmodels.stats.anova import anova_lm

from beakplanter.errors import InputError
from doe import anova, design, effects, formats
from doe.cli import cli
from tests.helpers import invoke

DATA = Path(__file__).parent / "data"
TABLE2 = {"a1": (0.8831, 1.0549), "b1": (0.9011, 0.9745), "c1": (0.2889, 0.4877),
          "a2": (0.3048, 0.4918), "b2": (0.2378, 0.3532), "c2": (0.1322, 0.1861)}
BBD3 = {"a2": (0.3048, 0.4918), "b2": (0.2378, 0.3532), "c2": (0.1322, 0.1861)}


def _space(levels, fixed=None):
    return formats.FactorSpace({k: formats.Factor(lo, hi) for k, (lo, hi) in levels.items()}, fixed or {})


def test_one_replicate_is_todays_table_byte_for_byte(tmp_path):
    f = tmp_path / "f.toml"
    formats.write_factors(f, _space(TABLE2))
    for extra in ([], ["--randomize", "--seed", "4"]):
        a, b = tmp_path / "a.csv", tmp_path / "b.csv"
        assert invoke(cli, "doe", ["pb", str(f), "-o", str(a), *extra])[0] == 0
        assert invoke(cli, "doe", ["pb", str(f), "-o", str(b), "--replicates", "1", *extra])[0] == 0
        assert a.read_bytes() == b.read_bytes() and "block" not in a.read_text().splitlines()[0]
    t4 = formats.read_design(DATA / "doe_table4.csv")
    assert t4.blocks is None and t4.n_blocks == 1


def test_replicated_pb_blocks_ids_and_std_order(tmp_path):
    f = tmp_path / "f.toml"
    formats.write_factors(f, _space(TABLE2))
    out = tmp_path / "pb.csv"
    code, _, err = invoke(cli, "doe", ["pb", str(f), "--replicates", "3", "--randomize", "--seed", "1",
                                       "-o", str(out)])
    assert code == 0, err
    assert out.read_text().splitlines()[0].startswith("run_id,std_order,block,a1_coded,a1,")
    t = formats.read_design(out)
    base = design.plackett_burman(_space(TABLE2))
    assert t.n_runs == 36 and t.blocks == [k for k in (1, 2, 3) for _ in range(12)]
    assert sorted(t.std_order) == list(range(1, 37))
    for k in (1, 2, 3):
        rows = [i for i, b in enumerate(t.blocks) if b == k]
        ids = [t.run_ids[i] for i in rows]
        assert sorted(ids) == [f"pb{i:02d}r{k}" for i in range(1, 13)]
        # each block is a full copy of the design (run pbNNrk is row NN of Table 4)
        for i in rows:
            j = base.run_ids.index(t.run_ids[i][:4])
            assert np.array_equal(t.coded[i], base.coded[j]) and t.std_order[i] == (k - 1) * 12 + j + 1
    # randomised within each block: the three blocks are in different orders
    assert len({tuple(r[:4] for r in t.run_ids[12 * k:12 * k + 12]) for k in range(3)}) == 3
    assert t.parameters("pb05r2") == formats.read_design(out).parameters("pb05r3")


def test_bbd_offset_labels_share_a_block_and_split_its_centre_copies(tmp_path):
    f = tmp_path / "f.toml"
    formats.write_factors(f, _space(BBD3, {"a1": 0.969}))
    out = tmp_path / "bbd.csv"
    assert invoke(cli, "doe", ["bbd", str(f), "--center", "5", "--replicates", "3", "-o", str(out)])[0] == 0
    mk = tmp_path / "runs.mk"
    code, _, err = invoke(cli, "doe", ["ids", str(out), "--make-var", "BBD_RUNS", "-o", str(mk)])
    assert code == 0, err
    lines = mk.read_text().splitlines()
    assert lines[0] == "BBD_RUNS := " + " ".join(f"bbd{i:02d}r{k}" for k in (1, 2, 3) for i in range(1, 18))
    labels = dict(ln.removeprefix("BLOCK_").split(" := ") for ln in lines[1:])
    assert labels["bbd01r2"] == labels["bbd12r2"] == "2" and labels["bbd13r2"] == "2"
    assert [labels[f"bbd{i}r3"] for i in range(13, 18)] == ["3", "3.2", "3.3", "3.4", "3.5"]
    # an unblocked design writes no labels
    assert invoke(cli, "doe", ["bbd", str(f), "-o", str(out)])[0] == 0
    assert invoke(cli, "doe", ["ids", str(out), "-o", str(mk)])[0] == 0
    assert len(mk.read_text().splitlines()) == 1


def test_bad_block_column_is_an_input_error(tmp_path):
    p = tmp_path / "d.csv"
    p.write_text("run_id,std_order,block,a_coded,a\nx1,1,0,-1,1.0\nx2,2,1,1,2.0\n")
    with pytest.raises(InputError, match="block numbers start at 1"):
        formats.read_design(p)


def _with_response(table, y, name="peak_resistance_N"):
    return replace(table, responses={name: np.asarray(y, float)})


def _frame(table, y):
    df = pd.DataFrame(table.coded, columns=table.names)
    df["y"] = y
    df["block"] = table.blocks
    df["cell"] = [",".join(f"{v:g}" for v in r) for r in table.coded]
    return df


def _pb3(seed=0):
    t = design.plackett_burman(_space(TABLE2), replicates=3)
    rng = np.random.default_rng(seed)
    x = t.coded
    y = 20 + 3 * x[:, 3] - 1.5 * x[:, 5] + 0.4 * x[:, 0] + np.array([0.0, 2.0, -1.0])[np.array(t.blocks) - 1]
    return _with_response(t, y + rng.normal(0, 0.8, len(y)))


def test_replicated_effects_use_pure_error_like_statsmodels():
    t = _pb3()
    y = t.responses["peak_resistance_N"]
    r = effects.main_effects(t, "Y1")
    assert r.method == "pure_error" and r.blocks == 3
    df = _frame(t, y)
    cm = smf.ols("y ~ C(block, Sum) + C(cell)", df).fit()
    assert r.df_error == int(cm.df_resid) == 22 and r.ms_error == pytest.approx(cm.ssr / cm.df_resid)
    full = smf.ols("y ~ C(block, Sum) + " + " + ".join(t.names), df).fit()
    for f in t.names:
        assert r.coef[f] == pytest.approx(full.params[f])
        assert r.effects[f] == pytest.approx(2 * full.params[f])
        se = full.bse[f] * np.sqrt(r.ms_error / full.mse_resid)
        assert r.se[f] == pytest.approx(2 * se)
        assert r.p[f] == pytest.approx(2 * stats.t.sf(abs(full.params[f] / se), 22))
    assert r.p["a2"] < 1e-6 and r.p["b1"] > 0.01
    doc = effects.effects_document(t, [r], 0.05)
    assert doc["responses"]["peak_resistance_N"]["standardized_by"] == "pure_error"
    assert doc["responses"]["peak_resistance_N"]["factors"]["a2"]["se"] == pytest.approx(r.se["a2"])


def test_unreplicated_effects_say_residual():
    t4 = formats.read_design(DATA / "doe_table4.csv")
    r = effects.main_effects(t4, "Y1")
    assert r.method == "residual" and r.df_error == 5 and r.se["a2"] == pytest.approx(2 * np.sqrt(r.ms_resid / 12))


def test_select_alpha_with_and_min(tmp_path):
    t = _pb3()
    y1 = t.responses["peak_resistance_N"]
    y2 = 5 + 2.0 * t.coded[:, 1] + np.random.default_rng(3).normal(0, 0.3, t.n_runs)
    t = replace(t, responses={"peak_resistance_N": y1, "adhered_mass_g": y2})
    doc = effects.effects_document(t, [effects.main_effects(t, r) for r in ("Y1", "Y2")], 0.05)
    kept, _, details = effects.select_details(doc, 3, "Y1", alpha=0.05)
    assert set(kept) <= {"a2", "c2", "a1"} and {"a2", "c2"} <= set(kept)
    assert all(d["significant"] for d in details.values())
    kept, _, details = effects.select_details(doc, 2, "Y1", alpha=0.05, also={"Y2": 1})
    assert kept == ["b1", "a2", "c2"] and details["b1"]["reason"] == "top of adhered_mass_g"
    # the plain rule keeps its choice and reports the ones that are not significant
    kept, _, details = effects.select_details(doc, 5, "Y1")
    assert len(kept) == 5 and not all(d["significant"] for d in details.values())
    kept, _, details = effects.select_details(doc, 3, "Y1", alpha=1e-40, minimum=3)
    assert len(kept) == 3 and all(d["reason"] == "fill" and not d["significant"] for d in details.values())
    with pytest.raises(InputError, match="no factor is significant"):
        effects.select_details(doc, 3, "Y1", alpha=1e-40)
    ej = tmp_path / "e.json"
    formats.write_json(ej, {"schema": formats.EFFECTS_SCHEMA, **doc})
    out = tmp_path / "sel.toml"
    code, _, err = invoke(cli, "doe", ["select", str(ej), "--top", "2", "--response", "Y1", "--alpha", "0.05",
                                       "--with", "Y2=1", "-o", str(out)])
    assert code == 0, err
    assert formats.read_factors(out).names == ["b1", "a2", "c2"]
    code, _, err = invoke(cli, "doe", ["select", str(ej), "--with", "Y2", "-o", str(out)])
    assert code == 2 and "RESPONSE=M" in err


def _bbd3(seed=0, center=5, k=3):
    t = design.box_behnken(_space(BBD3), center=center, replicates=k)
    rng = np.random.default_rng(seed)
    x = t.coded
    y = (24 + 6 * x[:, 0] + 1.5 * x[:, 1] - 2 * x[:, 2] + 0.8 * x[:, 0] * x[:, 2] + 4 * x[:, 0] ** 2
         + 0.6 * x[:, 1] ** 2 * x[:, 2] + np.linspace(-2, 2, k)[np.array(t.blocks) - 1])
    return _with_response(t, y + rng.normal(0, 0.7, len(y)))


def test_blocked_fit_matches_statsmodels_and_a_cell_means_model():
    t = _bbd3()
    y = t.responses["peak_resistance_N"]
    fit = anova.fit_model(t, "Y1", model="quadratic")
    df = _frame(t, y)
    rhs = "a2 + b2 + c2 + a2:b2 + a2:c2 + b2:c2 + I(a2**2) + I(b2**2) + I(c2**2)"
    full = smf.ols("y ~ C(block, Sum) + " + rhs, df).fit()
    blk = smf.ols("y ~ C(block, Sum)", df).fit()
    # the block SS comes out first (sequential ANOVA), then the model SS
    seq = anova_lm(full, typ=1)
    assert fit.anova["block"]["df"] == 2
    assert fit.anova["block"]["ss"] == pytest.approx(seq.loc["C(block, Sum)", "sum_sq"], rel=1e-10)
    assert fit.anova["model"]["ss"] == pytest.approx(blk.ssr - full.ssr, rel=1e-10)
    assert fit.anova["model"]["df"] == 9
    assert fit.anova["residual"]["ss"] == pytest.approx(full.ssr, rel=1e-10)
    assert fit.anova["residual"]["df"] == int(full.df_resid) == 51 - 10 - 2
    assert fit.anova["model"]["F"] == pytest.approx((blk.ssr - full.ssr) / 9 / full.mse_resid, rel=1e-10)
    # Type III term SS, coefficients and their standard errors
    t3 = anova_lm(full, typ=3)
    for term, name in (("a2", "a2"), ("a2:c2", "a2:c2"), ("a2^2", "I(a2 ** 2)")):
        assert fit.anova[term]["ss"] == pytest.approx(t3.loc[name, "sum_sq"], rel=1e-9)
        assert fit.coef[term] == pytest.approx(full.params[name], rel=1e-10)
        assert fit.se[term] == pytest.approx(full.bse[name], rel=1e-10)
    assert fit.coef["Intercept"] == pytest.approx(full.params["Intercept"], rel=1e-10)
    # pure error and lack of fit against the cell-means model with the blocks
    cm = smf.ols("y ~ C(block, Sum) + C(cell)", df).fit()
    assert fit.anova["pure_error"]["ss"] == pytest.approx(cm.ssr, rel=1e-10)
    assert fit.anova["pure_error"]["df"] == int(cm.df_resid) == 51 - 13 - 2
    lof = fit.anova["lack_of_fit"]
    assert lof["df"] == 3 and lof["ss"] == pytest.approx(full.ssr - cm.ssr, rel=1e-9)
    assert lof["p"] == pytest.approx(stats.f.sf((full.ssr - cm.ssr) / 3 / (cm.ssr / cm.df_resid), 3, cm.df_resid))
    # R^2 is of the variation left after the blocks
    assert fit.stats["r2"] == pytest.approx(1 - full.ssr / blk.ssr, rel=1e-10)
    # the equation has no block term, and the model document carries the block row
    doc = anova.model_document(fit)
    assert doc["anova"]["block"]["ss"] == pytest.approx(fit.anova["block"]["ss"])
    assert "block" not in doc["terms"] and doc["design"]["block"] == t.blocks
    # a prediction is for the average block: the intercept equals the unblocked mean model at balanced data
    assert fit.response_model().xtx_inv.shape == (10, 10)


def test_blocked_fit_summary_and_blocked_table_round_trip(tmp_path):
    t = _bbd3(seed=2)
    p = tmp_path / "r.csv"
    formats.write_design(p, t)
    back = formats.read_design(p)
    assert back.blocks == t.blocks
    fs = anova.fit_summary(back, "Y1")
    df = _frame(t, t.responses["peak_resistance_N"])
    lin = smf.ols("y ~ C(block, Sum) + a2 + b2 + c2", df).fit()
    blk = smf.ols("y ~ C(block, Sum)", df).fit()
    assert fs["models"]["linear"]["sequential"]["ss"] == pytest.approx(blk.ssr - lin.ssr, rel=1e-10)
    assert fs["models"]["linear"]["sequential"]["df"] == 3
    assert fs["suggested"] == "quadratic"


@pytest.mark.slow
def test_penetrate_block_label_gives_every_run_of_a_block_one_offset(tmp_path):
    """dem-run penetrate --block: the offset comes from (seed, block), not from the run id."""
    from dem_run import h5md
    from dem_run.cli import cli as dem_cli
    from tests.test_dem_run_bed import make_tiny_bed
    from tests.test_dem_run_penetrate import STROKE, _planter_cone

    bed = tmp_path / "bed.h5"
    code, _, err = make_tiny_bed(bed, extra=STROKE)
    assert code == 0, err
    stl = _planter_cone(tmp_path / "cone.stl", 30.0, 120.0)
    offsets = {}
    for rid, block in (("pb01r2", "2"), ("pb07r2", "2"), ("pb01r3", "3"), ("pb01x", None)):
        out = tmp_path / f"{rid}.h5"
        args = ["-q", "penetrate", str(bed), str(stl), "-o", str(out), "--run-id", rid, "--seed", "1",
                "--set", "penetration.dwell_s=0.0", "--set", "penetration.hold_s=0.0"]
        code, _, err = invoke(dem_cli, "dem-run", args + (["--block", block] if block else []))
        assert code == 0, err
        par = h5md.open_run(out).parameters
        assert par["run_id"] == rid and par.get("block") == block
        offsets[rid] = par["planter_offset_m"]
    assert offsets["pb01r2"] == offsets["pb07r2"] != offsets["pb01r3"]
    assert offsets["pb01x"] not in (offsets["pb01r2"], offsets["pb01r3"])


def test_blocked_fit_from_the_cli_with_report_and_plots(tmp_path):
    t = _bbd3(seed=5, k=2)
    res = tmp_path / "r.csv"
    formats.write_design(res, t)
    out, md = tmp_path / "m.json", tmp_path / "a.md"
    code, _, err = invoke(cli, "doe", ["fit", str(res), "--response", "Y1", "-o", str(out), "--report", str(md),
                                       "--plots", str(tmp_path / "plots"), "-q"])
    assert code == 0, err
    m = formats.read_model(out)
    assert m.doc["anova"]["block"]["df"] == 1 and m.df_resid == 34 - 10 - 1
    assert "| Block |" in md.read_text()


def test_collect_keeps_the_blocks(tmp_path):
    t = design.plackett_burman(_space(TABLE2), replicates=2)
    d = tmp_path / "d.csv"
    formats.write_design(d, t)
    res = tmp_path / "y.csv"
    res.write_text("run_id,peak_resistance_N\n" + "".join(f"{r},{i}.5\n" for i, r in enumerate(t.run_ids)))
    out = tmp_path / "r.csv"
    code, _, err = invoke(cli, "doe", ["collect", str(d), str(res), "-o", str(out)])
    assert code == 0, err
    back = formats.read_design(out)
    assert back.blocks == t.blocks and back.responses["peak_resistance_N"][13] == 13.5
