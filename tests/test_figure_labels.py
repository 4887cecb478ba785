"""Figures as a reader reads them: quantities named with units, and notes on responses that cannot be read."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from doe import plots
from doe.formats import factor_label, response_label


def test_response_labels_name_the_quantity_and_its_unit():
    assert response_label("peak_resistance_N") == "Y1, peak resistance [N]"
    assert response_label("Y2") == "Y2, adhered mass [g]"
    assert response_label("draft_force_N") == "draft force [N]"
    assert response_label("ratio") == "ratio"
    assert factor_label("a2") == "a2 (profile parameter, dimensionless)" and factor_label("d", "mm") == "d [mm]"


def _screen(effects, t, t_crit=2.0):
    return SimpleNamespace(effects=effects, t_crit=t_crit), np.asarray(t, float)


def test_screening_notes_say_when_a_chart_ranks_nothing():
    r, t = _screen({"a": 0.0, "b": 0.0}, [np.nan, np.nan])
    assert "zero" in plots._screening_note(r, t, False)
    r, t = _screen({"a": 1.5, "b": -1.5, "c": 1.5}, [3.0, 3.0, 3.0])
    assert "degenerate" in plots._screening_note(r, t, True)
    r, t = _screen({"a": 1.0, "b": 0.5}, [1.2, 0.6])
    assert "no effect is significant" in plots._screening_note(r, t, True)
    r, t = _screen({"a": 1.0, "b": 0.5}, [4.0, 0.6])
    assert plots._screening_note(r, t, True) == ""


def test_model_notes_for_constant_and_non_significant_models():
    base = dict(model="linear", terms=["Intercept", "a", "b"], alpha=0.05)
    assert "constant" in plots._model_note(SimpleNamespace(**{**base, "model": "constant", "terms": ["Intercept"]},
                                                           anova={}))
    assert "not significant (p = 0.300)" in plots._model_note(SimpleNamespace(**base, anova={"model": {"p": 0.3}}))
    assert plots._model_note(SimpleNamespace(**base, anova={"model": {"p": 0.001}})) == ""
