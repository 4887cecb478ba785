"""Files that dem-run writes and the readers other stages use.

The metrics JSON and the names the run file shares with its readers; the HDF5 (H5MD) state files are in
``dem_run.h5md``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

from beakplanter.atomic import atomic_open
from beakplanter.checks import finite, json_nulls
from beakplanter.errors import InputError
from beakplanter.provenance import read_tagged_json

METRICS_SCHEMA = "dem_run.metrics/1"

#: the adhered-soil measures of a penetration run, the keys of ``adhered_mass_g`` [g, full-model equivalent], each
#: defined in docs/dem_run.md ("Adhered soil"): three counted after the hold, one of soil lifted out of the bed, and
#: four from the planter's contact mass and load sampled during the stroke
ADHERED_MEASURES = ("contact", "layer", "cluster", "carried", "at_depth_contact", "mean_contact_descent",
                    "mean_contact_withdrawal", "hold_load")
#: run-file observable: mass of the bodies in contact with the planter at each force sample [kg]
CONTACT_MASS_OBSERVABLE = "planter_contact_mass"


@dataclass
class Metrics:
    """The response figures of one penetration run (``dem_run.metrics/1``).

    ``adhered_mass_g`` holds the adhered-soil measures (:data:`ADHERED_MEASURES`; a run made before a measure existed
    lacks it). ``run_id`` is the DOE run this simulation belongs to (None when not part of a
    design). Everything else the run reports is kept in ``extra``.
    """

    peak_resistance_N: float
    depth_at_peak_mm: float
    adhered_mass_g: dict[str, float]
    run_id: str | None = None
    extra: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)

    @property
    def adhered_contact_g(self) -> float:
        return float(self.adhered_mass_g["contact"])


def write_metrics(path: str | os.PathLike, metrics: Metrics, provenance: dict) -> None:
    doc = {
        "schema": METRICS_SCHEMA,
        "run_id": metrics.run_id,
        "peak_resistance_N": float(metrics.peak_resistance_N),
        "depth_at_peak_mm": float(metrics.depth_at_peak_mm),
        "adhered_mass_g": {k: float(v) for k, v in metrics.adhered_mass_g.items()},
        **metrics.extra,
        "provenance": provenance,
    }
    doc, nulls = json_nulls(doc)
    if nulls:
        doc["nulls"] = nulls
    with atomic_open(path) as fh:
        json.dump(doc, fh, indent=2, allow_nan=False)
        fh.write("\n")


def read_metrics(path: str | os.PathLike) -> Metrics:
    doc = read_tagged_json(path, METRICS_SCHEMA, f"run 'dem-run metrics RUN.h5 -o {path}'", what="metrics")
    try:
        peak = finite(doc.pop("peak_resistance_N"), f"{path}: peak_resistance_N")
        depth = finite(doc.pop("depth_at_peak_mm"), f"{path}: depth_at_peak_mm")
        adhered = {k: finite(v, f"{path}: adhered_mass_g.{k}", 0.0)
                   for k, v in dict(doc.pop("adhered_mass_g")).items()}
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{path}: missing or non-numeric field {exc}; regenerate with 'dem-run metrics'") from exc
    if "contact" not in adhered:
        raise InputError(f"{path}: adhered_mass_g has no 'contact' entry; regenerate with 'dem-run metrics'")
    doc.pop("schema", None)
    run_id = doc.pop("run_id", None)
    prov = doc.pop("provenance", {})
    return Metrics(peak, depth, adhered, None if run_id is None else str(run_id), extra=doc, provenance=prov)
