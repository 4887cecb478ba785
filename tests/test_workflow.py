"""The whole workflow (photos -> PB -> BBD -> optimum -> verification -> report) with the `test` preset.

This is CI's smoke test of the Makefile: it runs `make` exactly as a user would (same variables), in a scratch
build folder, and checks that the report is complete and made from this run's files.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workflow.report import RESPONSES, response_status_lines

ROOT = Path(__file__).resolve().parents[1]


def unstated_dead_responses(responses: dict, dropped: dict, report: str, allow_constant: bool) -> list[str]:
    """What a report hides about a response the simulation did not resolve (the same in every run): each such
    response must be stated "not resolved" in the report and recorded in optimum.json's ``dropped_from_D``, and
    ``--allow-constant`` must be visible when the models were fitted with it. Returns the problems found."""
    problems = []
    for resp, y in responses.items():
        if np.ptp(np.asarray(y, float)) == 0:
            if f"{RESPONSES.get(resp, resp)}: not resolved" not in report:
                problems.append(f"{resp} is {y[0]:g} in every run and the report does not say it is not resolved")
            if resp not in dropped:
                problems.append(f"{resp} is constant and optimum.json does not record it as dropped from D")
    if allow_constant and "--allow-constant" not in report:
        problems.append("the models were fitted with --allow-constant and the report does not say so")
    return problems


class _Model:
    def __init__(self, observed, argv):
        self.observed, self.provenance = np.asarray(observed, float), {"argv": argv}


class _Opt:
    def __init__(self, dropped):
        self.dropped_from_D = dropped


def test_a_report_silent_about_a_dead_response_is_caught():
    """The check the workflow test applies, on a report whose Y2 is 0.00 in all 17 runs."""
    y1, y2 = np.linspace(10, 20, 17), np.zeros(17)
    argv = ["doe", "fit", "--allow-constant"]
    models = {"peak_resistance_N": _Model(y1, argv), "adhered_mass_g": _Model(y2, argv)}
    dropped = {"adhered_mass_g": {"reason": "constant", "value": 0.0, "n_runs": 17, "note": "constant"}}
    responses = {"peak_resistance_N": y1, "adhered_mass_g": y2}
    silent = "## 7. Desirability optimum\n| D | 1.000 | 0.893 |\n"
    assert len(unstated_dead_responses(responses, {}, silent, True)) == 3
    stated = silent + "\n".join(response_status_lines(models, _Opt(dropped)))
    assert unstated_dead_responses(responses, dropped, stated, True) == []
    assert "Y2, adhered soil mass [g]: not resolved" in stated and "--allow-constant" in stated
    # both responses resolved and no constant model: nothing to state, nothing stated
    live = {"peak_resistance_N": _Model(y1, ["doe", "fit"]), "adhered_mass_g": _Model(y1 / 3, ["doe", "fit"])}
    assert response_status_lines(live, _Opt({})) == []


def _make(*args: str, timeout: int = 1500) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))
    return subprocess.run(["make", "-C", str(ROOT), *args], capture_output=True, text=True, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    if shutil.which("make") is None:
        pytest.skip("GNU make not installed")
    if not (Path(sys.executable).parent / "dem-run").exists():
        pytest.skip("console scripts not installed in this environment (run through `make test`)")
    build = tmp_path_factory.mktemp("wf") / "b"
    # VENV is the interpreter running the tests, so make neither creates nor reinstalls anything.
    venv = str(Path(sys.executable).parent.parent)
    proc = _make(f"VENV={venv}", "PRESET=test", f"B={build}", "-j2")
    assert proc.returncode == 0, (proc.stdout[-3000:] + proc.stderr[-3000:])
    return build, proc


def test_report_is_complete(built):
    build, proc = built
    report = (build / "report.md").read_text()
    for heading in ["Table 1", "Table 2", "Table 4", "Table 5", "Table 7", "Table 8", "Table 9", "Figs. 10–11"]:
        assert heading in report, heading
    # Every table row is filled from this run: no n/a in the run's own Y1/Y2 columns, no template markers.
    assert "TODO" not in report and "{" not in report.split("## 7.")[0]
    main = re.sub(r"<details.*?</details>", "", report, flags=re.S)  # the folded ANOVA reports list runs too
    rows = [line for line in main.splitlines() if re.match(r"\| (pb|bbd)\d+ ", line)]
    assert len(rows) == 12 + 17
    assert all("n/a" not in r for r in rows)
    assert "report:" in proc.stdout and "reduction" in proc.stdout
    check = subprocess.run([sys.executable, str(ROOT / "workflow" / "report.py"), "check", str(build / "report.html")],
                           capture_output=True, text=True)
    assert check.returncode == 0, check.stdout + check.stderr
    for figure in ("pb/effects.png", "figures/force_depth_compared.png", "compare/optimum/plots/velocity_field.png",
                   "compare/conventional/planter.png"):
        assert f'src="{figure}"' in report, figure
    assert (build / "compare" / "optimum" / "log.txt").read_text().count("dem-run: ") >= 1


def test_a_dead_response_is_stated(built):
    """A response that is the same in every Box-Behnken run (no soil adhered anywhere, say) cannot rank the
    designs: the run passes only if the report says "not resolved", optimum.json records it as dropped from D,
    and the report shows that the models were fitted with --allow-constant."""
    from doe.formats import read_design, read_model
    from optimize.formats import read_optimum

    build, _ = built
    report = (build / "report.md").read_text()
    opt = read_optimum(build / "optimum.json")
    allow = any("--allow-constant" in (read_model(build / "bbd" / f"model_{t}.json").provenance.get("argv") or [])
                for t in ("Y1", "Y2"))
    for design in ("pb", "bbd"):
        responses = read_design(build / design / "results.csv").responses
        # a response constant in the screening only is not dropped from D (the BBD decides): check the statement
        dropped = opt.dropped_from_D if design == "bbd" else {r: {} for r in responses}
        assert unstated_dead_responses(responses, dropped, report, allow) == [], design


def test_second_make_does_nothing(built):
    build, _ = built
    venv = str(Path(sys.executable).parent.parent)
    proc = _make(f"VENV={venv}", "PRESET=test", f"B={build}", "-q", str(build / "report.md"), timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_touching_one_input_rebuilds_only_its_dependents(built):
    build, _ = built
    venv = str(Path(sys.executable).parent.parent)
    (build / "bbd" / "model_Y2.json").touch()
    proc = _make(f"VENV={venv}", "PRESET=test", f"B={build}", "-n", str(build / "report.md"), timeout=300)
    planned = proc.stdout
    assert "optimize" in planned and "report.py" in planned
    assert "dem-run bed" not in planned and "planter-mesh --design" not in planned and "beakfit" not in planned
