"""One CLI vocabulary: --plot PATH for every figure (old names hidden, warned), '-' for text inputs, one --json."""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path

import pytest

from tests.helpers import invoke

DATA = Path(__file__).parent / "data"
RUN = DATA / "report_build"


def _clis():
    from beakfit.cli import cli as beakfit
    from dem_run.cli import cli as dem_run
    from doe.cli import cli as doe
    from optimize.cli import cli as optimize
    from planter_mesh.cli import cli as planter_mesh

    return {"beakfit": beakfit, "dem-run": dem_run, "doe": doe, "optimize": optimize, "planter-mesh": planter_mesh}


FIGURE_COMMANDS = [("beakfit", ["contour"], "--overlay"), ("beakfit", ["fit"], None), ("doe", ["effects"], "--pareto"),
                   ("doe", ["fit"], "--plots"), ("optimize", ["pareto"], None), ("dem-run", ["metrics"], None),
                   ("planter-mesh", [], "--preview")]


@pytest.mark.parametrize("prog, verb, old", FIGURE_COMMANDS)
def test_every_figure_option_is_plot_and_old_names_are_hidden(prog, verb, old):
    code, out, _ = invoke(_clis()[prog], prog, [*verb, "--help"])
    assert code == 0 and "--plot " in out
    if old:
        assert old not in out


def test_an_old_name_still_works_with_a_warning(tmp_path):
    png = tmp_path / "pareto.png"
    code, _, err = invoke(_clis()["doe"], "doe", ["effects", str(RUN / "pb" / "results.csv"), "-o",
                                                  str(tmp_path / "e.json"), "--pareto", str(png)])
    assert code == 0, err
    assert "doe: warning: --pareto is deprecated and will be removed; use --plot PNG" in err
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_plot_given_twice_is_a_usage_error(tmp_path):
    code, _, err = invoke(_clis()["doe"], "doe", ["effects", str(RUN / "pb" / "results.csv"), "-o",
                                                  str(tmp_path / "e.json"), "--pareto", str(tmp_path / "a.png"),
                                                  "--plot", str(tmp_path / "b.png")])
    assert code == 2 and "--plot given twice" in err
    assert not (tmp_path / "a.png").exists() and not (tmp_path / "b.png").exists()


def test_a_figure_needs_a_path_not_stdout(tmp_path):
    code, _, err = invoke(_clis()["doe"], "doe", ["effects", str(RUN / "pb" / "results.csv"), "-o",
                                                  str(tmp_path / "e.json"), "--plot", "-"])
    assert code == 2 and "not '-'" in err


def test_toml_and_json_inputs_read_stdin(tmp_path, monkeypatch):
    # doe levels ... -o - | doe pb - -o -
    monkeypatch.setattr(sys, "stdin", io.StringIO((RUN / "pb" / "factors.toml").read_text()))
    code, out, err = invoke(_clis()["doe"], "doe", ["pb", "-", "-o", "-"])
    assert code == 0, err
    assert out.splitlines()[0].startswith("run_id,std_order,") and len(out.splitlines()) == 13
    monkeypatch.setattr(sys, "stdin", io.StringIO((RUN / "pb" / "effects.json").read_text()))
    code, out, err = invoke(_clis()["doe"], "doe", ["select", "-", "--top", "3", "-o", "-"])
    assert code == 0, err
    assert "[factors." in out


def test_json_is_the_one_document_on_stdout(tmp_path):
    args = ["pb", str(RUN / "pb" / "factors.toml")]
    code, _, err = invoke(_clis()["doe"], "doe", [*args, "-o", "-", "--json"])
    assert code == 2 and "-o - and --json would both write to stdout" in err
    code, _, err = invoke(_clis()["doe"], "doe", ["--json", *args, "-o", "-"])
    assert code == 2
    code, out, err = invoke(_clis()["doe"], "doe", [*args, "-o", str(tmp_path / "d.csv"), "--json"])
    assert code == 0, err
    assert json.loads(out)["outputs"] == [str(tmp_path / "d.csv")]


def test_progress_lines_name_the_run(capsys):
    from dem_run import cli as dc
    from dem_run.driver import Progress

    assert dc._label("build/x/pb/run/pb03/run.h5") == "pb03" and dc._label("build/x/bed.h5") == "bed"
    show = dc._progress("pb03")
    show(Progress(10, 100, 0.01, 1.0, 9.0, 1e5, "penetrate"))
    assert capsys.readouterr().err.startswith("dem-run: [penetrate pb03] step 10/100")
