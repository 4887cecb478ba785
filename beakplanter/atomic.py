"""Atomic output: write to a temporary file in the target's folder, then rename.

A command that fails midway leaves no partial target behind. Inside :func:`output_batch` (the shared CLI opens
one around every command) the renames wait for the end of the batch: all outputs of one command appear
together when it succeeds, and none of them when it fails or is terminated.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

from beakplanter.errors import BeakplanterError


class Terminated(BaseException):
    """The process received SIGTERM: raised where it was, so every open output's temporary file is removed.

    A BaseException (not an Exception) so that no ``except Exception`` on the way swallows it.
    """


#: set by the shared CLI's SIGTERM handler; a batch that sees it at its end commits nothing
TERMINATE_REQUESTED = threading.Event()

class _Batch(list):
    """Pending (temporary, target) renames, and the outputs whose renames wait (the command's declared outputs)."""

    def __init__(self) -> None:
        super().__init__()
        self.files: set[str] = set()
        self.folders: set[str] = set()

    def holds(self, target: Path) -> bool:
        """A declared output, a sidecar of one (``r.xmf`` for ``r.h5``, ``t.csv.prov.json``), or a file in an
        output folder."""
        real = os.path.realpath(target)
        if real in self.files or os.path.dirname(real) in self.folders:
            return True
        stem = os.path.splitext(real)[0]
        return any(real.startswith(f + ".") or stem == os.path.splitext(f)[0] for f in self.files)


_batches: list[_Batch] = []


def declare_outputs(files=(), folders=()) -> None:
    """Name the outputs of the running command: inside :func:`output_batch` only their renames wait for its end.

    Other atomic writes (scratch files a library writes and reads back, in a folder it then removes) are renamed
    at once, as outside a batch.
    """
    if _batches:
        _batches[-1].files.update(os.path.realpath(f) for f in files)
        _batches[-1].folders.update(os.path.realpath(d) for d in folders)


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _remove(path: Path) -> None:
    with contextlib.suppress(FileNotFoundError, IsADirectoryError, PermissionError):
        path.unlink()


def _named(exc: OSError, target: Path) -> BeakplanterError:
    """An OSError about the hidden temporary file, told about the output instead."""
    why = exc.strerror or str(exc)
    folder = target.parent if str(target.parent) else Path(".")
    return BeakplanterError(f"{target}: cannot write it ({why} in folder {folder}); check the folder's "
                            f"permissions and free space")


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; on success rename it onto ``target``.

    The temporary file keeps the target's suffix (h5py, cv2 and trimesh pick formats from it).
    On any exception the temporary file is removed and ``target`` is left as it was. Inside an
    :func:`output_batch` the rename happens when the batch ends.
    """
    target = Path(target)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise BeakplanterError(f"{target}: folder {folder} does not exist; create it first")
    suffix = target.suffix if suffix is None else suffix
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.tmp-{os.getpid()}-", suffix=suffix, dir=folder)
    except OSError as exc:
        raise _named(exc, target) from exc
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        # mkstemp creates the file 0600; give the result the permissions a plain open() would (umask).
        os.chmod(tmp, 0o666 & ~_umask())
        if _batches and _batches[-1].holds(target):
            _batches[-1].append((tmp, target))
        else:
            os.replace(tmp, target)
    except OSError as exc:
        _remove(tmp)
        if exc.filename is not None and os.fspath(exc.filename) == str(tmp):
            raise _named(exc, target) from exc
        raise
    except BaseException:
        _remove(tmp)
        raise


@contextlib.contextmanager
def atomic_open(target: str | os.PathLike, mode: str = "w", **kwargs) -> Iterator:
    """Open ``target`` for writing atomically; ``-`` means standard output (text or bytes)."""
    if str(target) == "-":
        stream = sys.stdout.buffer if "b" in mode else sys.stdout
        yield stream
        stream.flush()
        return
    if "b" not in mode:
        kwargs.setdefault("encoding", "utf-8")
        kwargs.setdefault("newline", "")
    with atomic_path(target) as tmp, open(tmp, mode, **kwargs) as fh:
        yield fh


@contextlib.contextmanager
def output_batch() -> Iterator[list[tuple[Path, Path]]]:
    """Hold back the renames of the declared outputs (:func:`declare_outputs`); do them all when the block succeeds.

    On an exception, or when SIGTERM was received (:data:`TERMINATE_REQUESTED`), every temporary file is removed
    and no target changes. A rename that fails at the end removes the temporaries not yet renamed.
    """
    if _batches:  # nested: the outer batch commits
        yield _batches[-1]
        return
    pending = _Batch()
    _batches.append(pending)
    try:
        yield pending
        if TERMINATE_REQUESTED.is_set():
            raise Terminated()
    except BaseException:
        _batches.pop()
        for tmp, _ in pending:
            _remove(tmp)
        raise
    _batches.pop()
    for _tmp, target in pending:  # what would fail a rename, checked before the first one
        if target.is_dir():
            for t, _ in pending:
                _remove(t)
            raise BeakplanterError(f"{target}: is a folder; choose another output name")
    for i, (tmp, target) in enumerate(pending):
        try:
            os.replace(tmp, target)
        except OSError as exc:
            for rest, _ in pending[i:]:
                _remove(rest)
            raise _named(exc, target) from exc
