"""Checks on what a user hands in, shared by every reader: text that decodes, finite numbers in range, paths that
stay inside their scene's folder, binary files that are what their name says.

Each check raises :class:`~beakplanter.errors.InputError` with a one-line message that names the file (or the
option) and says what is expected.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

from beakplanter.errors import InputError


def range_text(lo: float | None = None, hi: float | None = None, lo_open: bool = False, hi_open: bool = False) -> str:
    """``"0 < x <= 1"``, ``"x >= 0"``, or ``"a finite number"``."""
    if lo is None and hi is None:
        return "a finite number"
    if hi is None:
        return f"x {'>' if lo_open else '>='} {lo:g}"
    if lo is None:
        return f"x {'<' if hi_open else '<='} {hi:g}"
    return f"{lo:g} {'<' if lo_open else '<='} x {'<' if hi_open else '<='} {hi:g}"


def finite(value, where: str, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
           hi_open: bool = False) -> float:
    """``value`` as a float that is finite and inside the given bounds; otherwise an InputError with the range."""
    expected = range_text(lo, hi, lo_open, hi_open)
    if isinstance(value, bool):
        raise InputError(f"{where}: {value!r} is not a number (expected {expected})")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{where}: {value!r} is not a number (expected {expected})") from None
    if not math.isfinite(v):
        raise InputError(f"{where}: {value!r} is not a finite number (expected {expected})")
    if (lo is not None and (v <= lo if lo_open else v < lo)) or (hi is not None and (v >= hi if hi_open else v > hi)):
        raise InputError(f"{where}: {v:g} is out of range (expected {expected})")
    return v


def read_text(path: str | os.PathLike, what: str, hint: str) -> str:
    """The whole text of a UTF-8 input (``-`` is standard input), a byte-order mark dropped.

    Missing files, folders and bytes that are not UTF-8 text (a binary file under a text name) are one-line
    InputErrors; ``what`` names the kind of file (``"design table"``), ``hint`` how to make one.
    """
    where = os.fspath(path)
    try:
        if where == "-":
            data = sys.stdin.buffer.read() if hasattr(sys.stdin, "buffer") else sys.stdin.read().encode()
        else:
            with open(path, "rb") as fh:
                data = fh.read()
    except FileNotFoundError:
        raise InputError(f"{where}: no such {what}; {hint}") from None
    except IsADirectoryError:
        raise InputError(f"{where}: is a folder, not a {what}; {hint}") from None
    return decode_text(data, where, what)


def decode_text(data: bytes, where: str, what: str) -> str:
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"{where}: not a text {what} (byte {exc.start} is not UTF-8; a binary file?); "
                         f"check that this is the right file") from None
    if "\x00" in text:
        raise InputError(f"{where}: not a text {what} (it holds NUL bytes; a binary file?); "
                         f"check that this is the right file")
    return text


def inside_folder(name: str, folder: str | os.PathLike, where: str) -> Path:
    """A path named inside a file in ``folder``: resolved against that folder only, and refused if it leaves it.

    Absolute paths and ``..`` that climb out of ``folder`` are refused: a scene file may only name files beside
    it or below it (give another file on the command line instead).
    """
    base = Path(folder).resolve()
    p = Path(name)
    if p.is_absolute():
        raise InputError(f"{where}: {name!r} is an absolute path; a scene file names files relative to its own "
                         f"folder ({base}) only")
    full = (base / p).resolve()
    if full != base and base not in full.parents:
        raise InputError(f"{where}: {name!r} leaves the scene file's folder {base}; put the file beside the scene "
                         f"file or below it")
    return full


def sniff_stl(path: str | os.PathLike) -> None:
    """Refuse a file that is neither a binary STL (84 + 50 n bytes) nor ASCII text starting with ``solid``."""
    p = Path(path)
    size = p.stat().st_size
    with open(p, "rb") as fh:
        head = fh.read(84)
    if size >= 84:
        n = int.from_bytes(head[80:84], "little")
        if size == 84 + 50 * n:
            return
    if head.lstrip()[:5].lower() == b"solid":
        try:
            head.decode("ascii")
        except UnicodeDecodeError:
            pass
        else:
            return
    raise InputError(f"{p}: not an STL file ({size} bytes: neither a binary STL of 84 + 50 x triangles bytes nor "
                     f"ASCII text starting with 'solid'); export the mesh as STL")


def json_nulls(doc, path: str = "") -> tuple[object, dict[str, str]]:
    """``doc`` with every NaN or infinity replaced by ``null``, and ``{dotted key: why}`` for each one.

    JSON has no NaN: a bare ``NaN`` makes the file unreadable to strict parsers. The writer stores the reasons
    beside the values (a ``nulls`` object) so a reader knows a null is "not defined", not "missing".
    """
    import numpy as np

    nulls: dict[str, str] = {}

    def walk(v, where):
        if isinstance(v, dict):
            return {k: walk(x, f"{where}.{k}" if where else str(k)) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [walk(x, f"{where}[{i}]") for i, x in enumerate(v)]
        if isinstance(v, np.ndarray):
            return walk(v.tolist(), where)
        if isinstance(v, (float, np.floating)) and not math.isfinite(float(v)):
            nulls[where] = f"{float(v)!r}: not defined for this run"
            return None
        if isinstance(v, np.generic):
            return v.item()
        return v

    return walk(doc, path), nulls
