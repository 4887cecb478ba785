"""docs/dem_run.md's table of scene keys states each key's default: it must be the default the scene reader
applies (dem_run/scene.py), key by key, so that the page cannot drift from the code."""

from __future__ import annotations

import dataclasses
import json
import re
import typing
from pathlib import Path

import pytest

from dem_run import scene as sc

DOC = Path(__file__).resolve().parents[1] / "docs" / "dem_run.md"


def _spec_class(section: str):
    """The spec class the scene reader fills from ``[section]``: the type of the Scene field of that name."""
    return typing.get_type_hints(sc.Scene)[section]


def documented_defaults() -> list[tuple[str, str, str]]:
    """(section, key, default as written) for every key of the table: a first cell reads `k` = `v`, or
    `k1`, `k2` = `v1`, `v2`, or `k1` = `v1`, `k2` = `v2`."""
    lines = DOC.read_text().splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("| key = default |"))
    out, section = [], None
    for ln in lines[start + 2:]:
        if not ln.startswith("|"):
            break
        first = ln.split(" | ")[0].lstrip("| ").strip()
        m = re.fullmatch(r"\*\*\[(\w+)\]\*\*", first)
        if m:
            section = m.group(1)
            continue
        tokens = re.findall(r"`([^`]*)`|(=)", first)
        keys, i = [], 0
        while i < len(tokens):
            text, eq = tokens[i]
            if eq:
                vals = [t for t, _ in tokens[i + 1:i + 1 + len(keys)]]
                out += [(section, k, v) for k, v in zip(keys, vals, strict=True)]
                i += 1 + len(keys)
                keys = []
            else:
                keys.append(text)
                i += 1
    return out


def _same(written: str, value) -> bool:
    if isinstance(value, bool):
        return written == str(value).lower()
    if isinstance(value, (int, float)):
        return float(written) == float(value)
    if isinstance(value, tuple):
        return tuple(json.loads(written)) == value
    return written.strip('"') == value


def test_the_table_covers_the_sections():
    assert {s for s, _, _ in documented_defaults()} == {"particles", "bin", "bed", "penetration", "solver",
                                                         "output"}


@pytest.mark.parametrize(("section", "key", "written"), documented_defaults())
def test_documented_default_is_the_readers(section, key, written):
    fields = {f.name: f for f in dataclasses.fields(_spec_class(section))}
    assert key in fields, f"docs/dem_run.md names [{section}] {key}, which the scene reader does not know"
    f = fields[key]
    value = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    assert _same(written, value), f"docs/dem_run.md: [{section}] {key} = {written}, the reader's default is {value!r}"
