"""Full-size synthetic photos through the whole pipeline, against their ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from beakfit import contour, gauss, synth
from beakfit.formats import TABLE1


def _run(name, seed, **kw):
    s = synth.render(synth.SynthSpec(TABLE1[name], name=name, seed=seed, **kw))
    ex = contour.extract(s.image)
    fit = gauss.fit_gauss(ex.contour.x_norm, ex.contour.y_norm, 2)
    assert fit.converged
    expected = np.array(s.truth["expected_params"])
    return s, ex, fit, np.abs(fit.params - expected), gauss.max_curve_diff(fit.params, expected)


def test_full_size_photo_end_to_end_meets_the_accuracy_target():
    s, ex, fit, dp, dcurve = _run("S3", 11, roll_deg=35.0, noise=10.0, blur=1.2)
    assert s.image.shape == (800, 1200, 3)
    assert np.linalg.norm(ex.tip_px - s.truth["tip_px"]) < 6
    assert np.linalg.norm(ex.base_px - s.truth["base_px"]) < 6
    assert np.degrees(np.arccos(min(1.0, abs(ex.axis @ np.array(s.truth["axis"]))))) < 0.5
    assert np.median(dp) <= 0.01 and dcurve <= 0.02
    # the extracted normalised curve itself against the exact one
    np.testing.assert_allclose(ex.contour.y_norm, np.interp(ex.contour.x_norm, s.truth["x_norm"],
                                                            s.truth["y_norm"]), atol=0.03)


def test_expected_fit_of_truth_curve_is_close_to_table1_shape():
    # g = (f - f(0)) / (max f - f(0)): the amplitudes scale by about 1/(fmax - f0), the rest barely moves
    x, y = synth.truth_curve(TABLE1["S4"], synth.ASPECT["S4"])
    fit = gauss.fit_gauss(x, y, 2)
    assert fit.r2 > 0.9995
    assert fit.params[1] == pytest.approx(TABLE1["S4"][1], abs=0.01)
    assert fit.params[4] == pytest.approx(TABLE1["S4"][4], abs=0.01)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TABLE1))
@pytest.mark.parametrize("roll", [-35.0, 0.0, 50.0])
def test_slow_grid_of_birds_and_rolls(name, roll):
    _, _, _, dp, dcurve = _run(name, int(roll) + 100, roll_deg=roll)
    assert np.median(dp) <= 0.01 and dcurve <= 0.02


def test_cluttered_background_still_extracts():
    _, _, _, dp, dcurve = _run("S1", 5, clutter=6, roll_deg=-20.0)
    assert np.median(dp) <= 0.01 and dcurve <= 0.03


def test_light_bird_on_dark_background_gives_the_same_contour():
    s = synth.render(synth.SynthSpec(TABLE1["S2"], name="S2", seed=4, width=600, height=400))
    a = contour.extract(s.image)
    b = contour.extract(255 - s.image)
    assert a.diagnostics["foreground"] == "dark" and b.diagnostics["foreground"] == "light"
    np.testing.assert_allclose(a.contour.y_norm, b.contour.y_norm, atol=1e-3)  # up to rounding of the blur


def test_two_beaks_on_one_head_are_refused():
    import cv2

    from beakplanter.errors import InputError

    img = np.full((400, 800), 200, np.uint8)
    cv2.circle(img, (400, 200), 60, 40, -1)
    cv2.fillPoly(img, [np.array([[360, 180], [360, 230], [100, 210]], np.int32),
                       np.array([[440, 180], [440, 230], [700, 205]], np.int32)], 40)
    with pytest.raises(InputError, match="more than one candidate beak"):
        contour.extract(img, where="two.png")
