"""Provenance records and schema-version checks shared by every file format."""

from __future__ import annotations

import datetime as _dt
import hashlib
import os
import sys
from collections.abc import Iterable

from beakplanter import __version__
from beakplanter.errors import InputError, SchemaError


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def make(
    tool: str | None = None,
    seed: int | None = None,
    inputs: Iterable[str | os.PathLike] = (),
    argv: list[str] | None = None,
    **extra,
) -> dict:
    """A provenance record: tool, version, argv, seed, input hashes and the creation time (UTC)."""
    argv = list(sys.argv) if argv is None else list(argv)
    if tool is None and argv:
        tool = os.path.basename(argv[0])
    records = []
    for path in inputs:
        p = os.fspath(path)
        records.append({"path": p, "sha256": sha256_file(p) if p != "-" and os.path.isfile(p) else None})
    record = {
        "tool": tool or "beakplanter",
        "version": __version__,
        "argv": argv,
        "seed": seed,
        "inputs": records,
        "created": _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat(),
    }
    record.update(extra)
    return record


def schema_id(name: str, major: int) -> str:
    """``"<stage>.<kind>/<major>"``, e.g. ``schema_id("beakfit.fit", 1) == "beakfit.fit/1"``."""
    return f"{name}/{major}"


def check_schema(found: object, expected: str, where: str) -> int:
    """Accept ``found`` if it names the same schema and major version as ``expected``.

    Returns the minor version (0 when absent). A minor version may only add fields, so any minor
    version of a known major is readable; another major, or another schema, is an error naming both.
    """
    name, _, major = expected.partition("/")
    if not isinstance(found, str) or "/" not in found:
        raise SchemaError(f"{where}: no schema tag (expected {expected!r}); is this a {name} file?")
    found_name, _, found_version = found.partition("/")
    if found_name != name:
        raise SchemaError(f"{where}: schema {found!r} is not {expected!r}; wrong kind of file")
    found_major, _, found_minor = found_version.partition(".")
    if found_major != major:
        raise SchemaError(
            f"{where}: schema version {found!r} is not supported by this reader ({expected!r}); "
            f"use a beakplanter release that writes {found!r}"
        )
    return int(found_minor) if found_minor.isdigit() else 0


def read_tagged_json(path: str | os.PathLike, schema: str, hint: str, what: str | None = None) -> dict:
    """Load a JSON object and check its ``"schema"`` tag against ``schema`` (see :func:`check_schema`).

    ``hint`` says how to make the file (``"run 'doe fit ...'"``) and ends the message when it is missing or
    unreadable; ``what`` names the kind of file in that message (``"no such fit file"``).
    """
    import json

    kind = f"{what} file" if what else "file"
    try:
        if str(path) == "-":  # standard input, as for every text format
            import sys

            doc = json.loads(sys.stdin.read())
        else:
            with open(path, encoding="utf-8") as fh:
                doc = json.load(fh)
    except FileNotFoundError as exc:
        raise InputError(f"{path}: no such {kind}; {hint}") from exc
    except IsADirectoryError as exc:
        raise InputError(f"{path}: is a folder, not a {kind}; {hint}") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        where = f" ({exc.msg} at line {exc.lineno})" if isinstance(exc, json.JSONDecodeError) else ""
        raise InputError(f"{path}: not valid JSON{where}; regenerate it ({hint})") from exc
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a JSON object with schema {schema!r}")
    check_schema(doc.get("schema"), schema, str(path))
    return doc
