"""doe effects / select: Table 5 to every printed digit, the Pareto chart, the choice of the BBD factors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from beakplanter.errors import InputError
from doe import effects, formats
from doe.cli import cli
from tests.helpers import invoke

DATA = Path(__file__).parent / "data"
T4 = DATA / "doe_table4.csv"

# Table 5 as printed: factor -> (effect Y1, contribution Y1 %, effect Y2, contribution Y2 %)
TABLE5 = {"a1": ("0.94", "2.97", "1.30", "5.59"), "b1": ("0.17", "0.10", "0.80", "2.12"),
          "c1": ("-0.60", "1.21", "-0.87", "2.48"), "a2": ("4.02", "54.83", "1.97", "12.79"),
          "b2": ("2.00", "13.50", "1.23", "5.03"), "c2": ("-2.84", "27.38", "-4.67", "72.00")}


def test_table5_every_printed_digit():
    t4 = formats.read_design(T4)
    r1 = effects.main_effects(t4, "Y1")
    r2 = effects.main_effects(t4, "Y2")
    for f, (e1, p1, e2, p2) in TABLE5.items():
        assert (f"{r1.effects[f]:.2f}", f"{r1.contribution_pct[f]:.2f}") == (e1, p1), f
        assert (f"{r2.effects[f]:.2f}", f"{r2.contribution_pct[f]:.2f}") == (e2, p2), f
    assert sum(r1.contribution_pct.values()) == pytest.approx(100.0)
    # standardized effects: residual of the 5 unassigned PB columns
    assert r1.df_resid == 5 and r1.method == "residual"
    assert r1.ranked()[:3] == ["a2", "c2", "b2"] and r2.ranked()[0] == "c2"
    assert r1.t["a2"] == pytest.approx(r1.coef["a2"] / np.sqrt(r1.ms_resid / 12))


def test_effects_need_two_levels():
    t7 = formats.read_design(DATA / "doe_table7.csv")
    with pytest.raises(InputError, match="two-level design"):
        effects.main_effects(t7, "Y1")


def test_lenth_when_no_residual():
    t4 = formats.read_design(T4)
    from doe import design

    # 11 factors in 12 runs leave no residual: Lenth's PSE standardizes the effects
    m = design.pb_matrix(11)
    y = t4.response("Y1")
    names = [f"x{i}" for i in range(11)]
    t = formats.DesignTable(t4.run_ids, t4.std_order, {n: (0.0, 1.0) for n in names}, m,
                            formats.real_from_coded(m, 0.0, 1.0), {}, {"y": y})
    r = effects.main_effects(t, "y")
    assert r.method == "lenth" and r.df_resid == 0 and np.all(np.isfinite(list(r.t.values())))


def test_cli_effects_pareto_and_select(tmp_path):
    out = tmp_path / "effects.json"
    png = tmp_path / "pareto.png"
    code, _, err = invoke(cli, "doe", ["effects", str(T4), "-o", str(out), "--pareto", str(png)])
    assert code == 0, err
    doc = json.loads(out.read_text())
    assert doc["schema"] == "doe.effects/1"
    assert round(doc["responses"]["peak_resistance_N"]["factors"]["a2"]["contribution_pct"], 2) == 54.83
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    sel = tmp_path / "bbd_factors.toml"
    code, _, err = invoke(cli, "doe", ["select", str(out), "--top", "3", "-o", str(sel)])
    assert code == 0, err
    space = formats.read_factors(sel)
    assert space.names == ["a2", "b2", "c2"]
    assert space.fixed == {"a1": 0.969, "b1": 0.9378, "c1": 0.3883}
    # ranking by adhered mass alone would keep a1 (5.59 %) over b2 (5.03 %)
    code, _, err = invoke(cli, "doe", ["select", str(out), "--top", "3", "--response", "Y2", "-o", str(sel)])
    assert code == 0, err
    assert formats.read_factors(sel).names == ["a1", "a2", "c2"]
    code, _, err = invoke(cli, "doe", ["select", str(out), "--top", "7", "-o", str(sel)])
    assert code == 1 and "--top must be between 1 and the number of factors (6)" in err


def test_exact_responses_give_valid_json(tmp_path):
    # a response exactly linear in the factors leaves a zero residual: t is infinite, written as null
    d = formats.read_design(T4)
    d.responses = {"y_N": 10 + 2 * d.coded[:, 3] - d.coded[:, 5]}
    src = tmp_path / "exact.csv"
    formats.write_design(src, d)
    out = tmp_path / "e.json"
    code, _, err = invoke(cli, "doe", ["effects", str(src), "-o", str(out), "--pareto", str(tmp_path / "p.png")])
    assert code == 0, err
    doc = json.loads(out.read_text())
    f = doc["responses"]["y_N"]["factors"]
    assert f["a2"]["effect"] == 4.0 and f["a2"]["t"] is None and f["a1"]["contribution_pct"] == 0.0
    assert doc["responses"]["y_N"]["ranking"][:2] == ["a2", "c2"]
