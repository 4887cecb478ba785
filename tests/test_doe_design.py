"""doe pb / bbd / levels / ids: the paper's standard orders, randomisation, fixed parameters, levels from fits."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from beakplanter.errors import InputError
from doe import design, formats
from doe.cli import cli
from doe.formats import Factor, FactorSpace
from tests.helpers import invoke

DATA = Path(__file__).parent / "data"
TABLE2 = {"a1": (0.9486, 0.9894), "b1": (0.8856, 0.9900), "c1": (0.3577, 0.4189), "a2": (0.3034, 0.4918),
          "b2": (0.2378, 0.3532), "c2": (0.1322, 0.1861)}


def _space(levels, fixed=None):
    return FactorSpace({k: Factor(*v) for k, v in levels.items()}, dict(fixed or {}))


def _classical_pb12() -> np.ndarray:
    gen = np.array([1, 1, -1, 1, 1, 1, -1, -1, -1, 1, -1], dtype=float)
    rows = [np.roll(gen, i) for i in range(11)] + [-np.ones(11)]
    return np.array(rows)


def test_pb_is_table4_and_the_classical_design():
    t4 = formats.read_design(DATA / "doe_table4.csv")
    d = design.plackett_burman(_space(TABLE2))
    np.testing.assert_array_equal(d.coded, t4.coded)
    np.testing.assert_array_equal(d.real, t4.real)
    assert d.run_ids == t4.run_ids and d.std_order == list(range(1, 13))
    np.testing.assert_array_equal(design.pb_matrix(11), _classical_pb12())
    m = design.pb_matrix(11)
    np.testing.assert_array_equal(m.T @ m, 12 * np.eye(11))
    np.testing.assert_array_equal(design.pb_matrix(3), m[:, :3])


def test_pb_factor_limit():
    with pytest.raises(InputError, match="1 to 11 factors, got 12"):
        design.pb_matrix(12)


def test_bbd_is_table7_with_fixed_parameters():
    t7 = formats.read_design(DATA / "doe_table7.csv")
    lv = {"a2": (0.3048, 0.4918), "b2": (0.2378, 0.3532), "c2": (0.1322, 0.1861)}
    d = design.box_behnken(_space(lv, t7.fixed), center=5)
    np.testing.assert_array_equal(d.coded, t7.coded)
    np.testing.assert_array_equal(d.real, t7.real)
    assert d.fixed == {"a1": 0.969, "b1": 0.9378, "c1": 0.3883}
    assert d.parameters("bbd07") == {"a2": 0.3048, "b2": 0.2955, "c2": 0.1861, "a1": 0.969, "b1": 0.9378,
                                     "c1": 0.3883}
    assert design.bbd_matrix(3, 0).shape == (12, 3)
    m4 = design.bbd_matrix(4, 3)
    assert m4.shape == (27, 4) and list(m4[1]) == [1, -1, 0, 0] and list(m4[2]) == [-1, 1, 0, 0]
    with pytest.raises(InputError, match="at least 3 factors"):
        design.bbd_matrix(2, 3)


def test_randomized_order_is_seeded_and_keeps_runs_together():
    sp = _space({"a2": (0.3048, 0.4918), "b2": (0.2378, 0.3532), "c2": (0.1322, 0.1861)})
    std = design.box_behnken(sp)
    r1 = design.box_behnken(sp, randomize=True, seed=7)
    r2 = design.box_behnken(sp, randomize=True, seed=7)
    r3 = design.box_behnken(sp, randomize=True, seed=8)
    assert r1.run_ids == r2.run_ids and r1.run_ids != r3.run_ids and r1.run_ids != std.run_ids
    for i, rid in enumerate(r1.run_ids):
        j = std.run_ids.index(rid)
        assert r1.std_order[i] == std.std_order[j]
        np.testing.assert_array_equal(r1.coded[i], std.coded[j])


def test_levels_from_table1_fits_reproduce_table2():
    from beakfit.formats import TABLE1

    fits = [SimpleNamespace(terms=[SimpleNamespace(a=v[0], b=v[1], c=v[2]), SimpleNamespace(a=v[3], b=v[4], c=v[5])])
            for v in TABLE1.values()]
    exact = design.levels_from_fits(fits)
    assert exact.levels["a2"] == (0.30348, 0.4918)
    rounded = design.levels_from_fits(fits, digits=4)
    assert rounded.levels == TABLE2  # outward rounding gives Table 2's 0.3034, not the nearest 0.3035
    with pytest.raises(InputError, match="different numbers of Gaussian terms"):
        design.levels_from_fits(fits[:1] + [SimpleNamespace(terms=fits[1].terms[:1])], ["x.json", "y.json"])
    with pytest.raises(InputError, match="at least two"):
        design.levels_from_fits(fits[:1])
    same = [fits[0], fits[0]]
    with pytest.raises(InputError, match="a1 is 0.9851 in every fit"):
        design.levels_from_fits(same)


def test_cli_levels_from_fit_files(tmp_path):
    import beakfit.formats as bf
    from beakplanter import provenance

    paths = []
    for name, v in bf.TABLE1.items():
        fit = bf.GaussFit(terms=[bf.GaussTerm(*v[:3]), bf.GaussTerm(*v[3:])], r2=0.99, rmse=0.02, rmse_n=0.02,
                          sse=0.01, n_points=100)
        p = tmp_path / f"{name}.json"
        bf.write_fit(p, fit, provenance.make(tool="beakfit"))
        paths.append(str(p))
    out = tmp_path / "factors.toml"
    code, _, err = invoke(cli, "doe", ["levels", *paths, "--digits", "4", "-o", str(out)])
    assert code == 0, err
    assert formats.read_factors(out).levels == TABLE2


def test_cli_pb_bbd_ids(tmp_path):
    f = tmp_path / "f.toml"
    formats.write_factors(f, _space(TABLE2))
    out = tmp_path / "pb.csv"
    code, _, err = invoke(cli, "doe", ["pb", str(f), "-o", str(out)])
    assert code == 0, err
    assert out.read_text() == "\n".join(
        ln.rsplit(",", 2)[0] for ln in (DATA / "doe_table4.csv").read_text().splitlines()) + "\n"
    sel = tmp_path / "sel.toml"
    formats.write_factors(sel, _space({"a2": (0.3048, 0.4918), "b2": (0.2378, 0.3532), "c2": (0.1322, 0.1861)},
                                      {"a1": 0.969, "b1": 0.9378, "c1": 0.3883}))
    bbd = tmp_path / "bbd.csv"
    code, _, err = invoke(cli, "doe", ["bbd", str(sel), "--center", "5", "--randomize", "--seed", "3", "-o", str(bbd)])
    assert code == 0, err
    d = formats.read_design(bbd)
    assert sorted(d.run_ids) == [f"bbd{i:02d}" for i in range(1, 18)] and d.fixed["b1"] == 0.9378
    mk = tmp_path / "runs.mk"
    code, _, err = invoke(cli, "doe", ["ids", str(bbd), "--make-var", "BBD_RUNS", "-o", str(mk)])
    assert code == 0, err
    assert mk.read_text() == f"BBD_RUNS := {' '.join(d.run_ids)}\n"
    code, out_text, _ = invoke(cli, "doe", ["ids", str(DATA / "doe_table4.csv")])
    assert out_text == "RUNS := " + " ".join(f"pb{i:02d}" for i in range(1, 13)) + "\n"


def test_cli_bad_levels_is_one_line_error(tmp_path):
    f = tmp_path / "f.toml"
    f.write_text("[factors.a2]\nlow = 0.5\nhigh = 0.3\n")
    out = tmp_path / "pb.csv"
    code, _, err = invoke(cli, "doe", ["pb", str(f), "-o", str(out)])
    assert code == 1 and not out.exists()
    assert err == f"doe: error: {f}: factor a2: low (0.5) must be below high (0.3); swap or correct the levels\n"
