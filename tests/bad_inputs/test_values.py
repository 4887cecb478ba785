"""Matrix rows: numbers out of range or not finite, garbage and binary files, truncated and edited tables,
designs with runs missing, paths a scene file may not name, response aliases.

Every row: the exit status, one error line matching its pattern, no output or temporary file left, no input
changed (see :mod:`tests.bad_inputs.matrix`).
"""

from __future__ import annotations

import os
import shutil
import struct
import zlib

from tests.bad_inputs.matrix import Row, check, rows_param

NOT_FINITE = r"is not a finite number \(expected "
OUT_OF_RANGE = r"is out of range \(expected "
BINARY = r"not a text .*\(byte \d+ is not UTF-8; a binary file\?\)"


def _write(name: str, data: bytes | str):
    def setup(d):
        (d / name).write_bytes(data if isinstance(data, bytes) else data.encode())
    return setup


def _garbage(name: str, n: int = 3000):
    # deterministic bytes that are neither UTF-8 nor any image, STL or HDF5 format
    return _write(name, bytes((i * 151 + 7) % 256 for i in range(n)) + b"\xff\xfe")


def _head(src: str, dst: str, lines: int):
    def setup(d):
        text = (d / src).read_text()
        (d / dst).write_text("".join(text.splitlines(keepends=True)[:lines]))
    return setup


def _truncate(name: str, lines: int):
    def setup(d):
        p = d / name
        p.write_text("".join(p.read_text().splitlines(keepends=True)[:lines]))
    return setup


def _edit(name: str, old: str, new: str):
    def setup(d):
        p = d / name
        p.write_text(p.read_text().replace(old, new, 1))
    return setup


def _png_header(name: str, w: int, h: int):
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return _write(name, b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IEND", b""))


def _constant_y1(d):
    lines = (d / "t4.csv").read_text().splitlines()
    head, rows = lines[0], [ln.split(",") for ln in lines[1:]]
    j = head.split(",").index("peak_resistance_N")
    for r in rows:
        r[j] = "20.0"
    (d / "t4c.csv").write_text("\n".join([head, *(",".join(r) for r in rows)]) + "\n")


def _scene_naming(value: str, key: str = "particles.file"):
    def setup(d):
        from dem_run import scene as sc

        sub = d / "scene"
        sub.mkdir()
        text = sc.preset_text("test")
        if key == "particles.file":
            text = text.replace("insert_packing = 0.25", f"insert_packing = 0.25\nfile = {value!r}")
        else:
            text += f'\n[[meshes]]\nfile = {value!r}\nposition_mm = [0.0, 0.0, 150.0]\n'
        (sub / "s.toml").write_text(text)
        (d / "outside.csv").write_text("secret first line\n")
    return setup


def _moved(src: str, dst: str, dx_mm: float):
    def setup(d):
        import trimesh

        mesh = trimesh.load(d / src, file_type="stl", force="mesh")
        mesh.apply_translation([dx_mm, 0.0, 0.0])
        mesh.export(d / dst)
    return setup


def _doe_written_factors_truncated(d):
    from doe import formats

    formats.write_factors(d / "w.toml", formats.read_factors(d / "factors.toml"), {"tool": "doe"})
    text = (d / "w.toml").read_text()
    (d / "w.toml").write_text(text[: text.index("[fixed]")])  # [fixed] and [provenance] lost


TABLE7_Y = _edit("t7.csv", "peak_resistance_N,adhered_mass_g", "Y1,Y2")


def _run_metrics(d):
    # the pool's metrics as run pb01's (doe collect takes the run id from the folder)
    (d / "pb01").mkdir()
    shutil.copy(d / "m.json", d / "pb01" / "metrics.json")
    (d / "m.json").unlink()


def _results_with_keys(old: str, new: str):
    # a results table doe wrote (Table 7 with Y2 collected as adhered_mass_g.carried), its sidecar then edited
    def setup(d):
        from dataclasses import replace

        from doe import formats

        t = formats.read_design(d / "t7.csv")
        formats.write_design(d / "r.csv", replace(t, metrics_keys={"adhered_mass_g": "adhered_mass_g.carried"}))
        side = d / "r.csv.prov.json"
        side.write_text(side.read_text().replace(old, new, 1))
        (d / "t7.csv").unlink()
    return setup


ROWS = [
    # 3. silent wrong answers: NaN, inf, 1e308 in options
    Row("beakfit-synth-curve-nan", "beakfit", "synth --curve 1,0.5,nan -o x.png", r"value 3 \(nan\) must be a finite",
        2),
    Row("beakfit-synth-curve-1e308", "beakfit", "synth --curve 1e308,0.5,0.1 -o x.png", r"\|x\| <= 1000", 2),
    Row("beakfit-synth-roll-inf", "beakfit", "synth --curve S1 --roll inf -o x.png", NOT_FINITE + r"-180 <= x <= 180",
        2),
    Row("beakfit-synth-noise-nan", "beakfit", "synth --curve S1 --noise nan -o x.png", NOT_FINITE + r"0 <= x <= 100",
        2),
    Row("beakfit-synth-size-huge", "beakfit", "synth --curve S1 --size 20000x20000 -o x.png",
        r"expected 200x150 up to 8000x8000", 2),
    Row("beakfit-fit-rmse-tol-nan", "beakfit", "fit c.csv -o f2.json --rmse-tol nan", NOT_FINITE, 2, ("c.csv",)),
    Row("planter-mesh-height-1e308", "planter-mesh", "--conventional --height 1e308 -o x.stl",
        OUT_OF_RANGE + r"0 < x <= 10000", 2),
    Row("planter-mesh-wall-nan", "planter-mesh", "--conventional --wall nan -o x.stl", NOT_FINITE, 2),
    Row("planter-mesh-params-nan", "planter-mesh", "--params nan,0.5,0.1,1,0.3,0.1 -o x.stl", r"a1.*not a finite", 1),
    Row("planter-mesh-params-1e308", "planter-mesh", "--params 1e308,0.5,0.1,1,0.3,0.1 -o x.stl",
        r"a1: 1e\+308 is out of range \(expected -1000 <= x <= 1000\)", 1),
    Row("optimize-importance-nan", "optimize", "y1.json y2.json --importance Y1=nan -o o.json", r"is not a number", 2,
        ("y1.json", "y2.json")),
    Row("optimize-importance-1e999", "optimize", "y1.json y2.json --importance Y1=1e999 -o o.json",
        r"out of range \(expected 1 <= x <= 5\)", 2, ("y1.json", "y2.json")),
    Row("optimize-limits-1e308", "optimize", "y1.json y2.json --limits Y1=0:1e308 -o o.json", r"out of range", 2,
        ("y1.json", "y2.json")),
    Row("doe-predict-at-nan", "doe", "predict y1.json --at a2=nan,b2=0.3,c2=0.15", r"a2=nan must be a finite", 2,
        ("y1.json",)),
    Row("doe-fit-predict-inf", "doe", "fit t7.csv --response Y1 -o y.json --predict a2=inf,b2=0.3,c2=0.15",
        r"a2=inf must be a finite", 2, ("t7.csv",)),
    Row("doe-bbd-level-nan", "doe", "bbd nan.toml -o d.csv", r"must be finite", 1,
        setup=_write("nan.toml", "[factors.a]\nlow = nan\nhigh = 1.0\n[factors.b]\nlow = 0\nhigh = 1\n"
                                 "[factors.c]\nlow = 0\nhigh = 1\n")),
    Row("doe-effects-response-nan", "doe", "effects t4n.csv -o e.json",
        r"response peak_resistance_N is not a number for run pb01 \('nan'\)", 1, ("t4.csv",),
        lambda d: (d / "t4n.csv").write_text((d / "t4.csv").read_text().replace(",29.86,", ",nan,", 1))),
    Row("doe-model-coefficient-nan", "optimize", "yn.json y2.json -o o.json", r"is not a finite number", 1,
        ("y1.json", "y2.json"), lambda d: (d / "yn.json").write_text(
            (d / "y1.json").read_text().replace('"Intercept": ', '"Intercept": NaN, "x_": ', 1))),
    Row("doe-results-csv-inf", "doe", "collect pb.csv r.csv -o out.csv", r"is not a finite number", 1, ("pb.csv",),
        _write("r.csv", "run_id,peak_resistance_N\npb01,inf\n")),
    Row("dem-run-metrics-json-nan", "optimize", "verify opt.json mn.json -o v.json", r"not a finite number", 1,
        ("opt.json", "m.json"), lambda d: (d / "mn.json").write_text(
            (d / "m.json").read_text().replace('"peak_resistance_N": ', '"peak_resistance_N": NaN, "x_": ', 1))),
    Row("optimize-optimum-factor-nan", "planter-mesh", "on.json -o x.stl", r"factors.a2 is not a finite number", 1,
        ("opt.json",), lambda d: (d / "on.json").write_text(
            (d / "opt.json").read_text().replace('"a2": ', '"a2": NaN, "x_": ', 1))),
    # a factor TOML with a typo'd section, an unknown key
    Row("doe-factors-typo-section", "doe", "pb typo.toml -o d.csv", r"unknown section or key fixd", 1,
        setup=_write("typo.toml", "[factors.a]\nlow = 0\nhigh = 1\n[fixd]\nb = 1\n")),
    Row("doe-factors-unknown-key", "doe", "pb typo.toml -o d.csv", r"unknown key\(s\) hgh", 1,
        setup=_write("typo.toml", "[factors.a]\nlow = 0\nhigh = 1\nhgh = 2\n")),
    # incomplete or duplicated designs; a constant response
    Row("doe-effects-pb-11-of-12", "doe", "effects t4_11.csv -o e.json", r"a1 is at \+1 in 6 runs and at -1 in 5",
        1, ("t4.csv",), _head("t4.csv", "t4_11.csv", 12)),
    Row("doe-effects-pb-run-twice", "doe", "effects t4d.csv -o e.json", r"not a complete two-level design", 1,
        ("t4.csv",), lambda d: (d / "t4d.csv").write_text(
            (d / "t4.csv").read_text() + (d / "t4.csv").read_text().splitlines()[1].replace("pb01", "pb13") + "\n")),
    Row("doe-fit-bbd-16-of-17", "doe", "fit t7_16.csv --response Y1 -o y.json",
        r"the edge point a2=-1, b2=-1 appears 0 time\(s\), others 1; the rows are not a complete Box-Behnken", 1,
        ("t7.csv",), lambda d: (d / "t7_16.csv").write_text(
            "".join(ln for k, ln in enumerate((d / "t7.csv").read_text().splitlines(True)) if k != 1))),
    Row("doe-collect-design-truncated", "doe", "collect pb.csv m.json -o r.csv",
        r"does not match its provenance pb.csv.prov.json \(11 rows, 12 recorded", 1, ("pb.csv", "pb.csv.prov.json",
                                                                                       "m.json"),
        _truncate("pb.csv", 12)),
    Row("doe-ids-design-edited", "doe", "ids bbd.csv", r"truncated or edited", 1, ("bbd.csv", "bbd.csv.prov.json"),
        _edit("bbd.csv", "bbd01", "bbdX1")),
    Row("beakfit-fit-contour-truncated", "beakfit", "fit c.csv -o f2.json", r"c.csv: does not match its provenance",
        1, ("c.csv", "c.csv.prov.json"), _truncate("c.csv", 40)),
    # 4. crashes where a diagnosis is due
    Row("planter-mesh-chord-tol-1e-9", "planter-mesh", "--conventional --chord-tol 1e-9 -o x.stl",
        r"--chord-tol 1e-09 implies about .* triangles, above the 10,000,000 .*use --chord-tol >= ", 1),
    Row("planter-mesh-angle-tol-1e-6", "planter-mesh", "--conventional --angle-tol 1e-6 -o x.stl",
        r"--angle-tol 1e-06 implies about", 1),
    Row("beakfit-contour-binary-csv", "beakfit", "fit bin.csv -o f2.json", BINARY, 1, setup=_garbage("bin.csv")),
    Row("doe-binary-design-csv", "doe", "effects bin.csv -o e.json", BINARY, 1, setup=_garbage("bin.csv")),
    Row("doe-binary-factor-toml", "doe", "pb bin.toml -o d.csv", BINARY, 1, setup=_garbage("bin.toml")),
    Row("doe-binary-results-csv", "doe", "collect pb.csv bin.csv -o r.csv", BINARY, 1, ("pb.csv",),
        _garbage("bin.csv")),
    Row("dem-run-binary-scene", "dem-run", "bed bin.toml -o b.h5", r"not a text \(TOML\) scene file", 1,
        setup=_garbage("bin.toml")),
    Row("dem-run-garbage-stl", "dem-run", "penetrate bed.h5 g.stl -o r.h5",
        r"g.stl: not an STL file \(3002 bytes", 1, ("bed.h5",), _garbage("g.stl")),
    Row("beakfit-photo-too-large", "beakfit", "contour huge.png -o c2.csv",
        r"20000 x 20000 px \(400 MP\); the extraction handles 40 MP after --downscale 1; pass --downscale 3.2", 1,
        setup=_png_header("huge.png", 20000, 20000)),
    Row("beakfit-photo-too-large-run", "beakfit", "run huge.png -o t.csv", r"pass --downscale 3.2", 1,
        setup=_png_header("huge.png", 20000, 20000)),
    Row("beakfit-photo-garbage", "beakfit", "contour bin.png -o c2.csv", r"cannot read the image", 1,
        setup=_garbage("bin.png")),
    # 5. messages that mislead no more
    Row("dem-run-penetrate-negative-seed", "dem-run", "penetrate bed.h5 cone.stl -o r.h5 --run-id S1 --seed -1",
        r"Invalid value for '--seed': -1 is not in the range x>=0", 2, ("bed.h5", "cone.stl")),
    Row("beakfit-synth-negative-seed", "beakfit", "synth --curve S1 --seed -3 -o x.png", r"not in the range x>=0", 2),
    Row("dem-run-resume-torn-working-file", "dem-run", "run --resume r.h5",
        r"\.r\.h5\.partial: the interrupted run's file is unreadable \(truncated or torn", 1, ("run.h5",),
        lambda d: (d / ".r.h5.partial").write_bytes((d / "run.h5").read_bytes()[:4096])),
    Row("dem-run-planter-outside-bin", "dem-run", "penetrate bed.h5 far.stl -o r.h5",
        r"far.stl: the tip is at x = 500.0, y = -?0.0 mm, outside the 150 x 150 mm bin", 1, ("bed.h5", "cone.stl"),
        _moved("cone.stl", "far.stl", 500.0)),
    Row("doe-factors-truncated", "doe", "bbd w.toml -o d.csv", r"w.toml: does not match its content_sha256", 1,
        ("factors.toml",), _doe_written_factors_truncated),
    # 8. paths named in scene files
    Row("dem-run-scene-particles-outside", "dem-run", "run scene/s.toml -o r.h5",
        r"particles.file: '../outside.csv' leaves the scene file's folder", 1, setup=_scene_naming("../outside.csv")),
    Row("dem-run-scene-particles-absolute", "dem-run", "run scene/s.toml -o r.h5",
        r"particles.file: '/etc/hostname' is an absolute path", 1, setup=_scene_naming("/etc/hostname")),
    Row("dem-run-scene-particles-cwd-not-searched", "dem-run", "run scene/s.toml -o r.h5",
        r"particles.file = 'outside.csv': no such file", 1, setup=_scene_naming("outside.csv")),
    Row("dem-run-scene-mesh-outside", "dem-run", "run scene/s.toml -o r.h5",
        r"meshes\[0\].file: '../cone.stl' leaves the scene file's folder", 1, ("cone.stl",),
        _scene_naming("../cone.stl", "meshes")),
    # 10. response aliases
    Row("doe-fit-y1-and-long-name", "doe", "fit t7b.csv --response Y1 -o y.json",
        r"columns Y1 and peak_resistance_N are both present", 1, ("t7.csv",),
        lambda d: (d / "t7b.csv").write_text((d / "t7.csv").read_text().replace(
            "peak_resistance_N,adhered_mass_g", "Y1,peak_resistance_N"))),
    # 11. doe collect --response NAME=METRICS_KEY
    Row("doe-collect-response-key-missing", "doe", "collect pb.csv pb01/metrics.json --response Y2=adhered_mass_g.wet "
        "-o r.csv", r"pb01/metrics.json: no adhered_mass_g\.wet in the metrics \(adhered_mass_g holds contact, layer, "
        r"cluster.*\); collect a key the file has", 1, ("pb.csv", "pb.csv.prov.json", "m.json"), _run_metrics),
    Row("doe-collect-response-top-key-missing", "doe", "collect pb.csv pb01/metrics.json --response draft_N=draft_N "
        "-o r.csv", r"no draft_N in the metrics \(its figures: peak_resistance_N, depth_at_peak_mm, adhered_mass_g, ",
        1, ("pb.csv", "pb.csv.prov.json", "m.json"), _run_metrics),
    Row("doe-collect-response-group-not-figure", "doe", "collect pb.csv pb01/metrics.json --response "
        "Y2=adhered_mass_g -o r.csv", r"adhered_mass_g in the metrics is not a figure but holds contact, layer, "
        r"cluster.*; name one of them, e\.g\. adhered_mass_g\.contact", 1, ("pb.csv", "pb.csv.prov.json", "m.json"),
        _run_metrics),
    Row("doe-collect-response-text-not-figure", "doe", "collect pb.csv pb01/metrics.json --response "
        "preset=scene -o r.csv", r"scene in the metrics is '[^']*', not a number; name a figure", 1,
        ("pb.csv", "pb.csv.prov.json", "m.json"), _run_metrics),
    Row("doe-collect-response-no-equals", "doe", "collect pb.csv m.json --response Y2 -o r.csv",
        r"'Y2': expected NAME=METRICS_KEY", 2, ("pb.csv", "m.json")),
    Row("doe-collect-response-bad-key", "doe", "collect pb.csv m.json --response Y2=adhered_mass_g. -o r.csv",
        r"'adhered_mass_g\.' is not a metrics key", 2, ("pb.csv", "m.json")),
    Row("doe-collect-response-twice", "doe", "collect pb.csv m.json --response Y2=adhered_mass_g.layer --response "
        "adhered_mass_g=adhered_mass_g.cluster -o r.csv", r"adhered_mass_g is given twice", 2, ("pb.csv", "m.json")),
    Row("doe-collect-response-other-unit", "doe", "collect pb.csv m.json --response Y1=energy_J -o r.csv",
        r"Y1 is the column peak_resistance_N in N and energy_J is in J; give the figure a column of its own", 2,
        ("pb.csv", "m.json")),
    Row("doe-fit-results-metrics-key-garbled", "doe", "fit r.csv --response Y2 -o y.json",
        r"r.csv: its provenance r.csv.prov.json has a garbled metrics_keys", 1, ("t7.csv",),
        _results_with_keys('"adhered_mass_g.carried"', '"adhered mass"')),
    Row("doe-fit-results-metrics-key-stray", "doe", "fit r.csv --response Y2 -o y.json",
        r"r.csv: its provenance r.csv.prov.json names the metrics key of energy_J, which is not a response column", 1,
        ("t7.csv",), _results_with_keys('"adhered_mass_g": ', '"energy_J": ')),
]


@rows_param(ROWS)
def test_row(row, pool, folder, monkeypatch):
    check(row, pool, folder, monkeypatch)


def test_constant_response_has_no_t_or_p(pool, folder, monkeypatch):
    """A response that is the same in every run: effects 0, a warning, and no t or p (null in the JSON)."""
    import json

    from doe.cli import cli
    from tests.helpers import invoke

    shutil.copy(pool / "t4.csv", folder / "t4.csv")
    _constant_y1(folder)
    monkeypatch.chdir(folder)
    code, _, err = invoke(cli, "doe", ["effects", "t4c.csv", "--response", "Y1", "-o", "e.json"])
    assert code == 0, err
    assert "is the same in every run; it has no effects, and no t or p is reported" in err
    doc = json.loads((folder / "e.json").read_text())
    factors = doc["responses"]["peak_resistance_N"]["factors"]
    assert all(f["t"] is None and f["p"] is None and f["effect"] == 0.0 for f in factors.values())


def test_paper_tables_with_y1_y2_columns_are_read(pool, folder, monkeypatch):
    """The paper's Table 7 typed in with columns Y1, Y2 (no provenance sidecar): both are responses."""
    from doe import formats

    shutil.copy(pool / "t7.csv", folder / "t7.csv")
    TABLE7_Y(folder)
    t = formats.read_design(folder / "t7.csv")
    assert list(t.responses) == ["peak_resistance_N", "adhered_mass_g"]
    assert t.response_name("Y1") == "peak_resistance_N"
    assert not os.path.exists(folder / "t7.csv.prov.json")
