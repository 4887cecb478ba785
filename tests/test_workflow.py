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

import pytest

ROOT = Path(__file__).resolve().parents[1]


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
