"""Matrix rows for the input classes every command must survive: a missing file, an empty file, a folder, a
half-written file, a file of a future schema version. One row per (command, input slot, class).
"""

from __future__ import annotations

import json

from tests.bad_inputs.matrix import Row, check, rows_param

#: (command with X for the bad input, the good inputs it also needs)
COMMANDS = [
    ("beakfit fit X -o o.json", ()),
    ("beakfit contour X -o o.csv", ()),
    ("beakfit run X -o o.csv", ()),
    ("planter-mesh X -o o.stl", ()),
    ("planter-mesh --design X --run pb01 -o o.stl", ()),
    ("dem-run bed X -o o.h5", ()),
    ("dem-run penetrate X cone.stl -o o.h5", ("cone.stl",)),
    ("dem-run penetrate bed.h5 X -o o.h5", ("bed.h5",)),
    ("dem-run metrics X -o o.json", ()),
    ("doe levels X -o o.toml", ()),
    ("doe pb X -o o.csv", ()),
    ("doe bbd X -o o.csv", ()),
    ("doe ids X", ()),
    ("doe collect X m.json -o o.csv", ("m.json",)),
    ("doe collect pb.csv X -o o.csv", ("pb.csv", "pb.csv.prov.json")),
    ("doe effects X -o o.json", ()),
    ("doe fit X --response Y1 -o o.json", ()),
    ("doe predict X --at a2=0.4,b2=0.3,c2=0.15", ()),
    ("doe select X -o o.toml", ()),
    ("optimize X y2.json -o o.json", ("y2.json",)),
    ("optimize pareto X y2.json -o o.csv", ("y2.json",)),
    ("optimize verify X m.json -o o.json", ("m.json",)),
    ("optimize verify opt.json X -o o.json", ("opt.json",)),
    ("optimize verify opt.json m.json --reference X -o o.json", ("opt.json", "m.json")),
]


def _empty(d):
    (d / "empty").write_bytes(b"")


def _folder(d):
    (d / "folder").mkdir()


def _half(src: str):
    def setup(d):
        data = (d / src).read_bytes()
        (d / "half").write_bytes(data[: len(data) // 2])
    return setup


def _future(src: str, dst: str):
    def setup(d):
        doc = json.loads((d / src).read_text())
        name, _, _ = doc["schema"].partition("/")
        doc["schema"] = f"{name}/9"
        (d / dst).write_text(json.dumps(doc))
    return setup


def _rows() -> list[Row]:
    rows = []
    for cmd, needs in COMMANDS:
        tool = cmd.split()[0]
        rest = cmd[len(tool) + 1:]
        slug = f"{tool}-{rest.split()[0]}" if not rest.startswith(("X", "-")) else tool
        slot = rest.split().index("X") if "X" in rest.split() else 0
        key = f"{slug}-arg{slot}"
        folder_code = 1 if tool == "dem-run" else 2
        rows += [
            Row(f"{key}-missing", tool, rest.replace("X", "nofile"), r"nofile: (no such|No such file)", 1, needs),
            Row(f"{key}-empty", tool, rest.replace("X", "empty"), r"empty: ", 1, needs, _empty),
            Row(f"{key}-folder", tool, rest.replace("X", "folder"), r"(is a (directory|folder)|folder: no such)",
                folder_code, needs, _folder),
            Row(f"{key}-half-written", tool, rest.replace("X", "half"), r"half: ", 1, (*needs, "y1.json"),
                _half("y1.json")),
        ]
    # a file from a future major version names both versions
    for cmd, src, needs in [("doe levels X -o o.toml", "f.json", ()),
                            ("planter-mesh X -o o.stl", "f.json", ()),
                            ("doe predict X --at a2=0.4,b2=0.3,c2=0.15", "y1.json", ()),
                            ("optimize X y2.json -o o.json", "y1.json", ("y2.json",)),
                            ("optimize verify X m.json -o o.json", "opt.json", ("m.json",)),
                            ("optimize verify opt.json X -o o.json", "m.json", ("opt.json",)),
                            ("doe collect pb.csv X -o o.csv", "m.json", ("pb.csv", "pb.csv.prov.json"))]:
        tool = cmd.split()[0]
        rest = cmd[len(tool) + 1:]
        rows.append(Row(f"{tool}-{rest.split()[0]}-{src}-future-version", tool, rest.replace("X", "future.json"),
                        r"schema version '[a-z_.]+/9' is not supported by this reader", 1, (*needs, src),
                        _future(src, "future.json")))
    return rows


ROWS = _rows()


@rows_param(ROWS)
def test_row(row, pool, folder, monkeypatch):
    check(row, pool, folder, monkeypatch)
