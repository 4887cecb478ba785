"""A response that is the same in every design run (no soil adheres in any run, say).

`doe fit --allow-constant` writes a constant model with a notice instead of failing, and `optimize` leaves that
response out of D with a warning, so the workflow goes on and says why.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from doe.cli import cli as doe_cli
from doe.formats import read_model
from optimize.cli import cli as optimize_cli
from tests.helpers import invoke

TABLE7 = Path(__file__).parent / "data" / "doe_table7.csv"


def _constant_y2(tmp_path: Path) -> Path:
    rows = list(csv.DictReader(TABLE7.open()))
    for r in rows:
        r["adhered_mass_g"] = "0.0"
    out = tmp_path / "results.csv"
    with out.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return out


def test_constant_response_is_an_error_without_the_flag(tmp_path):
    res = _constant_y2(tmp_path)
    code, _, err = invoke(doe_cli, "doe", ["fit", str(res), "--response", "Y2", "-o", str(tmp_path / "m.json")])
    assert code == 1 and "the same in every run" in err and not (tmp_path / "m.json").exists()


def test_constant_model_and_optimum_of_the_other_response(tmp_path):
    res = _constant_y2(tmp_path)
    m1, m2, opt = tmp_path / "m1.json", tmp_path / "m2.json", tmp_path / "opt.json"
    assert invoke(doe_cli, "doe", ["fit", str(res), "--response", "Y1", "--model", "quadratic", "-o", str(m1)])[0] == 0
    code, _, err = invoke(doe_cli, "doe", ["fit", str(res), "--response", "Y2", "--allow-constant", "-o", str(m2)])
    assert code == 0 and "0 in every one of the 17 runs" in err
    model = read_model(m2)
    assert model.model == "constant" and model.terms == ["Intercept"]
    assert np.allclose(model.predict(np.array([[0.35, 0.3, 0.15]])), 0.0)

    code, _, err = invoke(optimize_cli, "optimize", [str(m1), str(m2), "--goal", "Y1=min", "--goal", "Y2=min",
                                                     "-o", str(opt)])
    assert code == 0, err
    assert "left out of D" in err
    doc = json.loads(opt.read_text())
    # With Y2 out of D, the optimum is Y1's alone: Y1 at least as low as at the paper's corner, where D = 1 held.
    assert doc["predicted"]["adhered_mass_g"] == 0.0
    y1_model = read_model(m1)
    corner = y1_model.predict(np.array([[0.3048, 0.3532, 0.1861]]))[0]
    assert doc["predicted"]["peak_resistance_N"] <= corner + 1e-6
    assert list(doc["d"]) == ["peak_resistance_N"]
    # optimum.json says which response D left out and why, for the report to state it
    dropped = doc["dropped_from_D"]
    assert list(dropped) == ["adhered_mass_g"]
    assert dropped["adhered_mass_g"]["reason"] == "constant" and dropped["adhered_mass_g"]["n_runs"] == 17
    assert dropped["adhered_mass_g"]["value"] == 0.0 and "not resolved" in dropped["adhered_mass_g"]["note"]
    from optimize.formats import read_optimum

    assert read_optimum(opt).dropped_from_D == dropped


def test_every_response_constant_is_an_error(tmp_path):
    res = _constant_y2(tmp_path)
    m2 = tmp_path / "m2.json"
    invoke(doe_cli, "doe", ["fit", str(res), "--response", "Y2", "--allow-constant", "-o", str(m2)])
    code, _, err = invoke(optimize_cli, "optimize", [str(m2), "-o", str(tmp_path / "o.json")])
    assert code == 1 and "nothing to optimise" in err and not (tmp_path / "o.json").exists()
