"""Join response figures to the rows of a design table (``doe collect``)."""

from __future__ import annotations

import csv
import logging
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from beakplanter.errors import InputError
from doe.formats import DEFAULT_METRICS_KEYS, DesignTable, check_name, metrics_value

log = logging.getLogger(__name__)


@dataclass
class Record:
    """The responses of one run, the file they came from (for error messages) and, for a metrics file, the
    metrics key of each response."""

    source: str
    run_id: str
    values: dict[str, float]
    keys: dict[str, str] = field(default_factory=dict)


def join(table: DesignTable, records: list[Record]) -> DesignTable:
    """A results table: the design with one response column per collected figure.

    Every design run needs exactly one record; a record for a run the design lacks is an error too. A column's
    metrics key is recorded (``metrics_keys``) when every record that gives the column has the same one.
    """
    by_run: dict[str, Record] = {}
    for rec in records:
        if rec.run_id not in table.run_ids:
            raise InputError(f"{rec.source}: run {rec.run_id!r} is not in the design {table.source}; "
                             f"is this file from another design?")
        if rec.run_id in by_run:
            raise InputError(f"run {rec.run_id} has results in both {by_run[rec.run_id].source} and {rec.source}; "
                             f"keep one")
        by_run[rec.run_id] = rec
    missing = [r for r in table.run_ids if r not in by_run]
    if missing:
        shown = ", ".join(missing[:8]) + (", ..." if len(missing) > 8 else "")
        raise InputError(f"no results for run(s) {shown} of {table.source}; run them (or pass their files) and "
                         f"collect again")
    columns: list[str] = []
    for rec in records:
        columns += [c for c in rec.values if c not in columns]
    design_cols = set(table.names) | {f"{n}_coded" for n in table.names} | set(table.fixed)
    clash = [c for c in columns if c in design_cols]
    if clash:
        raise InputError(f"response column {clash[0]} has the name of a design column; rename it")
    responses = {k: v.copy() for k, v in table.responses.items() if k not in columns}
    replaced = [k for k in table.responses if k in columns]
    if replaced:
        log.warning("%s: replacing the response column(s) %s with the collected values", table.source,
                    ", ".join(replaced))
    for c in columns:
        responses[c] = np.array([by_run[r].values.get(c, math.nan) for r in table.run_ids], dtype=float)
        absent = [r for r in table.run_ids if not math.isfinite(responses[c][table.run_ids.index(r)])]
        if absent:
            log.warning("response %s has no value for run(s) %s", c, ", ".join(absent[:8]))
    keys = {k: v for k, v in table.metrics_keys.items() if k not in columns}
    for c in columns:
        used = {rec.keys.get(c) for rec in records if c in rec.values}
        if len(used) == 1 and None not in used:
            keys[c] = used.pop()
    return replace(table, responses=responses, metrics_keys=keys)


def _infer_run_id(path: str, run_ids: list[str]) -> str | None:
    p = Path(path)
    for cand in (p.stem, p.parent.name):
        if cand in run_ids:
            return cand
    return None


def records_from_metrics(path: str | os.PathLike, run_ids: list[str], keys: dict[str, str] | None = None) -> Record:
    """One run's responses from a ``dem_run.metrics/1`` file: column -> the figure at its metrics key (``keys``,
    by default Y1 = ``peak_resistance_N`` and Y2 = ``adhered_mass_g.contact``). The run id is taken from the file,
    else from its name or folder (``run/bbd03/metrics.json``)."""
    from dem_run.formats import read_metrics

    keys = dict(DEFAULT_METRICS_KEYS) if keys is None else dict(keys)
    m = read_metrics(path)
    rid = m.run_id if m.run_id is not None else _infer_run_id(str(path), run_ids)
    if rid is None:
        raise InputError(f"{path}: metrics carry no run_id and neither the file nor its folder is named after a "
                         f"run; rerun with 'dem-run penetrate --run-id ID' or rename it")
    return Record(str(path), str(rid), {c: metrics_value(m, k, str(path)) for c, k in keys.items()}, keys)


def records_from_csv(path: str | os.PathLike, table: DesignTable) -> list[Record]:
    """Rows of any CSV with a ``run_id`` column; its other columns (design columns aside) are responses."""
    import io

    from beakplanter.checks import read_text

    rows = list(csv.reader(io.StringIO(read_text(path, "results file", "give a CSV with a run_id column"))))
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    if not rows or "run_id" not in [h.strip() for h in rows[0]]:
        raise InputError(f"{path}: a results CSV needs a run_id column; add it")
    header = [h.strip() for h in rows[0]]
    skip = {"run_id", "std_order", *table.names, *(f"{n}_coded" for n in table.names), *table.fixed}
    cols = [(j, h) for j, h in enumerate(header) if h not in skip]
    for _, h in cols:
        check_name(h, str(path))
    out = []
    for k, r in enumerate(rows[1:], start=2):
        if len(r) != len(header):
            raise InputError(f"{path}: line {k} has {len(r)} fields, the header has {len(header)}")
        vals: dict[str, float] = {}
        for j, h in cols:
            s = r[j].strip()
            if s == "":
                continue
            try:
                vals[h] = float(s)
            except ValueError:
                raise InputError(f"{path}: line {k}: {h} = {s!r} is not a number; fix it or leave it empty") from None
            if not math.isfinite(vals[h]):
                raise InputError(f"{path}: line {k}: {h} = {s!r} is not a finite number; fix it or leave it empty")
        out.append(Record(str(path), r[header.index("run_id")].strip(), vals))
    return out
