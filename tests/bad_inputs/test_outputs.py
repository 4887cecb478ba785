"""Matrix rows: an output onto an input, two outputs on one file, an output folder that is missing.

Refused before any work, exit 2 (a usage error) or 1, nothing written, no input changed.
"""

from __future__ import annotations

import os

from tests.bad_inputs.matrix import Row, check, rows_param

ONTO = "is an input of this command"


def _link(src: str, dst: str):
    def setup(d):
        os.symlink(src, d / dst)
    return setup


def _hard(src: str, dst: str):
    def setup(d):
        os.link(d / src, d / dst)
    return setup


ROWS = [
    # 1. an output onto an input: refused before any work (exit 2)
    Row("beakfit-fit-onto-input", "beakfit", "fit c.csv -o c.csv", ONTO, 2, ("c.csv",)),
    Row("beakfit-fit-onto-symlink", "beakfit", "fit c.csv -o l.csv", ONTO + r" \(the same file as c.csv\)", 2,
        ("c.csv",), _link("c.csv", "l.csv")),
    Row("beakfit-fit-onto-hardlink", "beakfit", "fit h.csv -o c.csv", ONTO, 2, ("c.csv",), _hard("c.csv", "h.csv")),
    Row("beakfit-contour-onto-photo", "beakfit", "contour s1.png -o c.csv --overlay s1.png", ONTO, 2, ("s1.png",)),
    Row("planter-mesh-onto-fit", "planter-mesh", "f.json -o body.stl --info f.json", ONTO, 2, ("f.json",)),
    Row("planter-mesh-onto-design", "planter-mesh", "--design pb.csv --run pb01 -o pb.csv", ONTO, 2, ("pb.csv",)),
    Row("dem-run-penetrate-onto-bed", "dem-run", "penetrate bed.h5 cone.stl -o bed.h5", ONTO, 2,
        ("bed.h5", "cone.stl")),
    Row("dem-run-metrics-onto-run", "dem-run", "metrics run.h5 -o run.h5", ONTO, 2, ("run.h5",)),
    Row("dem-run-metrics-csv-onto-run", "dem-run", "metrics run.h5 -o m2.json --csv run.h5", ONTO, 2, ("run.h5",)),
    Row("dem-run-bed-onto-scene", "dem-run", "bed s.toml -o s.toml", ONTO, 2,
        setup=lambda d: (d / "s.toml").write_text("[scene]\n")),
    Row("doe-pb-onto-factors", "doe", "pb factors.toml -o factors.toml", ONTO, 2, ("factors.toml",)),
    Row("doe-collect-onto-design", "doe", "collect pb.csv m.json -o pb.csv", ONTO, 2, ("pb.csv", "m.json")),
    Row("doe-effects-onto-results", "doe", "effects t4.csv -o t4.csv", ONTO, 2, ("t4.csv",)),
    Row("doe-fit-report-onto-results", "doe", "fit t7.csv --response Y1 -o y.json --report t7.csv", ONTO, 2,
        ("t7.csv",)),
    Row("optimize-solve-onto-model", "optimize", "y1.json y2.json -o y2.json", ONTO, 2, ("y1.json", "y2.json")),
    Row("optimize-verify-onto-metrics", "optimize", "verify opt.json m.json -o m.json", ONTO, 2,
        ("opt.json", "m.json")),
    # two outputs on one file
    Row("beakfit-two-outputs-one-file", "beakfit", "contour s1.png -o o.png --overlay o.png",
        "is also the output of --out", 2, ("s1.png",)),
    Row("doe-fit-two-outputs-one-file", "doe", "fit t7.csv --response Y1 -o y.json --report y.json",
        "is also the output of --out", 2, ("t7.csv",)),
    # 2. an output folder that is missing: refused before the first output is written (exit 1)
    Row("planter-mesh-info-nodir", "planter-mesh", "f.json -o body.stl --info nodir/i.json",
        r"nodir/i.json: folder nodir does not exist", 1, ("f.json",)),
    Row("planter-mesh-preview-nodir", "planter-mesh", "f.json -o body.stl --preview nodir/p.png",
        r"nodir/p.png: folder nodir does not exist", 1, ("f.json",)),
    Row("beakfit-overlay-nodir", "beakfit", "contour s1.png -o c.csv --overlay nodir/o.png",
        r"nodir/o.png: folder nodir does not exist", 1, ("s1.png",)),
    Row("beakfit-plot-nodir", "beakfit", "fit c.csv -o f2.json --plot nodir/p.png",
        r"nodir/p.png: folder nodir does not exist", 1, ("c.csv",)),
    Row("doe-fit-report-nodir", "doe", "fit t7.csv --response Y1 -o y.json --report nodir/r.md",
        r"nodir/r.md: folder nodir does not exist", 1, ("t7.csv",)),
    Row("doe-effects-pareto-nodir", "doe", "effects t4.csv -o e.json --pareto nodir/p.png",
        r"nodir/p.png: folder nodir does not exist", 1, ("t4.csv",)),
    Row("optimize-pareto-plot-nodir", "optimize", "pareto y1.json y2.json -o f.csv --plot nodir/f.png",
        r"nodir/f.png: folder nodir does not exist", 1, ("y1.json", "y2.json")),
    Row("dem-run-metrics-csv-nodir", "dem-run", "metrics run.h5 -o m2.json --csv nodir/fd.csv",
        r"nodir/fd.csv: folder nodir does not exist", 1, ("run.h5",)),
]


@rows_param(ROWS)
def test_row(row, pool, folder, monkeypatch):
    check(row, pool, folder, monkeypatch)
