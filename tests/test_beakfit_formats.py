"""beakfit file formats: fit JSON, contour CSV and run table round trips and their errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from beakfit import formats
from beakplanter.errors import InputError, SchemaError


def _fit():
    return formats.GaussFit(
        terms=[formats.GaussTerm(0.98, 0.9, 0.41), formats.GaussTerm(0.3, 0.29, 0.18)],
        r2=0.99, rmse=0.02, rmse_n=0.019, sse=0.0376, n_points=100, stderr=[0.01, float("nan"), 0.02, 0, 0, 0],
        converged=True, aic=-700.0, bic=-680.0, dfe=94, method="trf", n_starts=10, n_in_basin=9,
    )


def test_table1_has_four_rows_with_base_term_first():
    assert set(formats.TABLE1) == {"S1", "S2", "S3", "S4"}
    for row in formats.TABLE1.values():
        assert len(row) == 6 and row[1] > row[4]  # b1 (base side) > b2 (anterior bump)


def test_fit_round_trip(tmp_path):
    path = tmp_path / "fit.json"
    formats.write_fit(path, _fit(), provenance={"tool": "test"})
    doc = json.loads(path.read_text())
    assert doc["schema"] == "beakfit.fit/1"
    assert doc["terms"][0] == {"a": 0.98, "b": 0.9, "c": 0.41}
    assert doc["stderr"][1] is None  # NaN is written as null, the file stays strict JSON
    back = formats.read_fit(path)
    assert back.parameters() == pytest.approx({"a1": 0.98, "b1": 0.9, "c1": 0.41, "a2": 0.3, "b2": 0.29, "c2": 0.18})
    assert back.r2 == 0.99 and back.n_points == 100 and back.converged and back.provenance == {"tool": "test"}
    assert math.isnan(back.stderr[1])
    assert back(np.array([0.9]))[0] == pytest.approx(0.98 + 0.3 * math.exp(-(((0.9 - 0.29) / 0.18) ** 2)))


def test_fit_reader_rejects_other_schema_and_bad_terms(tmp_path):
    path = tmp_path / "f.json"
    path.write_text(json.dumps({"schema": "beakfit.fit/2", "terms": []}))
    with pytest.raises(SchemaError, match="beakfit.fit/2"):
        formats.read_fit(path)
    formats.write_fit(path, _fit(), provenance={})
    doc = json.loads(path.read_text())
    doc["terms"][0]["c"] = 0
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="c must be > 0"):
        formats.read_fit(path)
    with pytest.raises(InputError, match="no such fit file"):
        formats.read_fit(tmp_path / "missing.json")


def test_contour_round_trip_and_short_contour(tmp_path):
    n = 20
    c = formats.Contour(*(np.linspace(0, 1, n) * (k + 1) for k in range(7)))
    path = tmp_path / "c.csv"
    formats.write_contour(path, c)
    assert path.read_text().splitlines()[0] == "s_px,x_norm,y_norm,u_px,v_px,x_px,y_px"
    back = formats.read_contour(path)
    np.testing.assert_allclose(back.y_norm, c.y_norm)
    path = tmp_path / "hand.csv"  # a table typed by hand: no provenance sidecar
    path.write_text("x_norm,y_norm\n0,0\n1,1\n")
    with pytest.raises(InputError, match="contour too short"):
        formats.read_contour(path)
    path.write_text("x,y\n0,0\n")
    with pytest.raises(InputError, match="expected columns"):
        formats.read_contour(path)


def test_table_round_trip(tmp_path):
    path = tmp_path / "t.csv"
    row = {"image": "a.png", **_fit().parameters(), "r2": 0.99, "rmse": 0.02, "rmse_n": 0.019, "sse": 0.03,
           "n_points": 100, "converged": True, "status": "ok", "warnings": ""}
    formats.write_table(path, [row], n_terms=2)
    back = formats.read_table(path)
    assert back[0]["image"] == "a.png" and back[0]["a1"] == 0.98 and back[0]["n_points"] == 100
