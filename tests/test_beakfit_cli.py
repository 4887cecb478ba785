"""beakfit commands end to end: synth -> contour -> fit -> run, and the one-line errors of the issue."""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest

from beakfit import gauss
from beakfit.cli import cli
from beakfit.formats import read_contour, read_fit, read_table, read_truth
from tests.helpers import invoke


def bf(*args):
    return invoke(cli, "beakfit", [str(a) for a in args])


@pytest.fixture(scope="module")
def small_bird(tmp_path_factory):
    d = tmp_path_factory.mktemp("bird")
    png, truth = d / "s2.png", d / "s2.json"
    code, _, err = bf("synth", "--curve", "S2", "--seed", 3, "--size", "600x400", "-o", png, "--truth", truth)
    assert code == 0, err
    return png, truth


def test_synth_is_deterministic_in_seed(tmp_path):
    a, b, c = tmp_path / "a.png", tmp_path / "b.png", tmp_path / "c.png"
    for out, seed in ((a, 1), (b, 1), (c, 2)):
        assert bf("synth", "--curve", "S4", "--seed", seed, "--size", "400x300", "-o", out)[0] == 0
    ia, ib, ic = (cv2.imread(str(p)) for p in (a, b, c))
    assert ia.shape == (300, 400, 3)
    assert np.array_equal(ia, ib) and not np.array_equal(ia, ic)


def test_synth_flags_reach_the_truth(tmp_path):
    t = tmp_path / "t.json"
    code, _, err = bf("synth", "--curve", "0.9,0.8,0.4,0.3,0.3,0.15", "--roll", 33, "--scale", 0.8, "--facing",
                      "right", "--noise", 4, "--blur", 1.5, "--clutter", 2, "--size", "800x600",
                      "-o", tmp_path / "x.png", "--truth", t)
    assert code == 0, err
    truth = read_truth(t)
    assert truth["roll_deg"] == 33 and truth["facing"] == "right" and truth["clutter"] == 2
    assert truth["noise"] == 4 and truth["blur"] == 1.5 and len(truth["x_norm"]) == 100


def test_synth_bad_curve_is_a_usage_error(tmp_path):
    code, _, err = bf("synth", "--curve", "1,2", "-o", tmp_path / "x.png")
    assert code == 2 and "multiple of 3" in err and err.count("\n") == 1
    code, _, err = bf("synth", "--curve", "S1", "-o", "-")
    assert code == 2


def test_contour_fit_chain_on_a_small_photo(small_bird, tmp_path):
    png, truth_path = small_bird
    csv_path, ov, fit_path, plot = (tmp_path / n for n in ("c.csv", "ov.png", "f.json", "f.png"))
    code, _, err = bf("contour", png, "-o", csv_path, "--overlay", ov, "--points", 60)
    assert code == 0, err
    c = read_contour(csv_path)
    assert c.n_points == 60
    assert c.x_norm[0] == 0 and c.y_norm[0] == 0 and c.x_norm.max() == pytest.approx(1.0)
    assert np.ptp(c.y_norm) == pytest.approx(1.0)
    truth = read_truth(truth_path)
    assert np.hypot(c.x_px[0] - truth["tip_px"][0], c.y_px[0] - truth["tip_px"][1]) < 6
    assert np.hypot(c.x_px[-1] - truth["base_px"][0], c.y_px[-1] - truth["base_px"][1]) < 6
    assert cv2.imread(str(ov)).shape == (400, 600, 3)
    code, out, err = bf("fit", csv_path, "-o", fit_path, "--plot", plot, "--json")
    assert code == 0, err
    fit = read_fit(fit_path)
    doc = json.loads(fit_path.read_text())
    assert {"schema", "terms", "r2", "rmse", "rmse_n", "sse", "n_points", "stderr", "converged",
            "provenance"} <= set(doc)
    assert fit.n_points == 60 and fit.converged and len(fit.stderr) == 6
    assert fit.terms[0].b > fit.terms[1].b
    # against the photo's ground truth (not the fitter's own fit of it): within two pixels of the beak's height
    from tests.test_beakfit_pipeline import truth_errors

    dev_px, db_px = truth_errors(fit.params, truth)
    assert dev_px <= 2.0 and db_px <= 3.0
    assert json.loads(out)["metrics"]["r2"] == pytest.approx(fit.r2)
    assert plot.stat().st_size > 1000


def test_fit_terms_auto_records_the_selection(small_bird, tmp_path):
    png, _ = small_bird
    csv_path = tmp_path / "c.csv"
    assert bf("contour", png, "-o", csv_path)[0] == 0
    code, out, err = bf("fit", csv_path, "-o", "-", "--terms", "auto", "--max-terms", 3)
    assert code == 0, err
    doc = json.loads(out)
    table = doc["model_selection"]["table"]
    assert doc["model_selection"]["criterion"] == "bic" and set(table) == {"1", "2", "3"}
    bics = {int(k): v["bic"] for k, v in table.items() if "bic" in v}
    assert doc["n_terms"] == min(bics, key=bics.get)
    # the contour is a 2-term profile to within the extraction accuracy
    code, out, err = bf("fit", csv_path, "-o", "-", "--terms", "auto", "--criterion", "rmse")
    assert code == 0 and json.loads(out)["n_terms"] == 2
    assert bf("fit", csv_path, "-o", "-", "--terms", "x")[0] == 2


@pytest.mark.parametrize("case, message", [
    ("flat", "no object found"),
    ("two", "more than one candidate beak"),
    ("cut", "beak touches the image border"),
    ("small", "contour too short"),
])
def test_contour_errors_are_one_line_exit_1(small_bird, tmp_path, case, message):
    png, _ = small_bird
    img = cv2.imread(str(png))
    args = []
    if case == "flat":
        img = (128 + np.random.default_rng(0).normal(0, 5, img.shape[:2])).clip(0, 255).astype(np.uint8)
    elif case == "two":
        img = np.hstack([img, img])
    elif case == "cut":
        tip_x = int(read_truth(small_bird[1])["tip_px"][0])
        img = img[:, tip_x + 15:] if read_truth(small_bird[1])["facing"] == "left" else img[:, :tip_x - 15]
    else:
        args = ["--downscale", "8"]
    path = tmp_path / f"{case}.png"
    cv2.imwrite(str(path), img)
    out = tmp_path / "c.csv"
    code, _, err = bf("contour", path, "-o", out, *args)
    assert code == 1
    assert err.startswith(f"beakfit: error: {path}: {message}") and err.count("\n") == 1, err
    assert not out.exists()


def test_unreadable_image_is_an_error(tmp_path):
    p = tmp_path / "x.png"
    p.write_text("not an image")
    code, _, err = bf("contour", p, "-o", tmp_path / "c.csv")
    assert code == 1 and "cannot read the image" in err


def _write_csv(path, x, y):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["x_norm", "y_norm"])
        w.writerows(zip(x, y, strict=True))


def test_fit_not_converged_is_an_error(tmp_path):
    p = tmp_path / "flat.csv"
    _write_csv(p, np.linspace(0, 1, 50), np.zeros(50))
    out = tmp_path / "f.json"
    code, _, err = bf("fit", p, "-o", out)
    assert code == 1 and err.startswith(f"beakfit: error: {p}: fit not converged") and err.count("\n") == 1
    assert not out.exists()


@pytest.mark.parametrize("name, lo, hi, end", [("S1", 0.0, 0.7, "base"), ("S3", 0.2, 1.0, "tip"),
                                                 ("S4", 0.0, 1.0, None)])
def test_high_r2_with_cut_end_warns(tmp_path, name, lo, hi, end):
    from beakfit.formats import TABLE1

    x = np.linspace(0, 1, 100)
    y = gauss.model(lo + (hi - lo) * x, np.array(TABLE1[name]))  # a contour that lost part of the beak
    p = tmp_path / "cut.csv"
    _write_csv(p, x, (y - y[0]) / np.ptp(y))
    code, _, err = bf("fit", p, "-o", tmp_path / "f.json")
    assert code == 0
    fit = read_fit(tmp_path / "f.json")
    assert fit.r2 > 0.99
    if end is None:
        assert err == "" and fit.warnings == []
    else:
        assert f"{end} may be cut off" in err
        assert any(f"{end} may be cut off" in w for w in fit.warnings)


def test_run_writes_one_row_per_photo_and_keep_going(small_bird, tmp_path):
    png, _ = small_bird
    bad = tmp_path / "bad.png"
    cv2.imwrite(str(bad), np.full((100, 100), 200, np.uint8))
    out = tmp_path / "t.csv"
    code, _, err = bf("run", png, png, "-o", out)
    assert code == 0, err
    rows = read_table(out)
    assert len(rows) == 2 and rows[0]["a1"] == rows[1]["a1"] and rows[0]["status"] == "ok"
    assert out.read_text().splitlines()[0].startswith("image,a1,b1,c1,a2,b2,c2,r2,rmse,rmse_n,sse,n_points")
    code, _, err = bf("run", png, bad, "-o", tmp_path / "u.csv")
    assert code == 1 and "no object found" in err and not (tmp_path / "u.csv").exists()
    code, _, err = bf("run", png, bad, "-o", tmp_path / "u.csv", "--keep-going")
    assert code == 0
    rows = read_table(tmp_path / "u.csv")
    assert rows[1]["status"].startswith("error:") and np.isnan(rows[1]["a1"])


def test_downscale_keeps_input_pixel_coordinates(small_bird, tmp_path):
    png, truth_path = small_bird
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert bf("contour", png, "-o", a)[0] == 0
    assert bf("contour", png, "-o", b, "--downscale", "1.5")[0] == 0
    ca, cb = read_contour(a), read_contour(b)
    assert np.hypot(ca.x_px[-1] - cb.x_px[-1], ca.y_px[-1] - cb.y_px[-1]) < 4  # the base, in input pixels
    assert abs(ca.u_px[-1] - cb.u_px[-1]) < 0.03 * ca.u_px[-1]  # the beak length, in input pixels
    np.testing.assert_allclose(ca.y_norm, cb.y_norm, atol=0.06)
