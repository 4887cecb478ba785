"""Full-size synthetic photos through the whole pipeline, against their ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from beakfit import contour, gauss, synth
from beakfit.formats import TABLE1


def truth_errors(fit_params, truth) -> tuple[float, float]:
    """The fit against the photo's ground truth, in pixels of the rendered beak: the largest deviation of the
    fitted curve from the exact normalised profile (in beak heights), and the largest error of the two Gaussian
    centres b1, b2 against the profile's own (in beak lengths). Widths and amplitudes trade along a flat valley
    of the least-squares fit (and the normalisation shifts the amplitudes), so they are judged through the curve."""
    x = np.linspace(0.0, 1.0, 401)
    g, _, _ = synth.profile(truth["params"], x)
    dev = float(np.max(np.abs(gauss.model(x, np.asarray(fit_params)) - g)))
    db = float(np.max(np.abs(np.asarray(fit_params)[[1, 4]] - np.asarray(truth["params"])[[1, 4]])))
    return dev * truth["beak_height_px"], db * truth["beak_length_px"]


def _run(name, seed, **kw):
    s = synth.render(synth.SynthSpec(TABLE1[name], name=name, seed=seed, **kw))
    ex = contour.extract(s.image)
    fit = gauss.fit_gauss(ex.contour.x_norm, ex.contour.y_norm, 2)
    assert fit.converged
    dev_px, db_px = truth_errors(fit.params, s.truth)
    return s, ex, fit, dev_px, db_px


def test_full_size_photo_end_to_end_meets_the_accuracy_target():
    s, ex, fit, dev_px, db_px = _run("S3", 11, roll_deg=35.0, noise=10.0, blur=1.2)
    assert s.image.shape == (800, 1200, 3)
    assert np.linalg.norm(ex.tip_px - s.truth["tip_px"]) < 6
    assert np.linalg.norm(ex.base_px - s.truth["base_px"]) < 6
    assert np.degrees(np.arccos(min(1.0, abs(ex.axis @ np.array(s.truth["axis"]))))) < 0.5
    # within one pixel of the true profile, the Gaussian centres within three
    assert dev_px <= 1.0 and db_px <= 3.0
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
    _, _, _, dev_px, db_px = _run(name, int(roll) + 100, roll_deg=roll)
    assert dev_px <= 1.5 and db_px <= 3.0


def test_cluttered_background_still_extracts():
    _, _, _, dev_px, db_px = _run("S1", 5, clutter=6, roll_deg=-20.0)
    assert dev_px <= 2.0 and db_px <= 3.0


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
