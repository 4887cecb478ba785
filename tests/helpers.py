"""Helpers for running stage commands in-process."""

from __future__ import annotations


def use_threads(n: int) -> int:
    """Set numba's thread count to ``n``, or to all it has when that is fewer, and return the count set.

    A test that names a thread count and gets fewer says so (a warning in the test summary) instead of passing
    silently on one thread. The caller restores the previous count.
    """
    import warnings

    import numba

    have = int(numba.config.NUMBA_NUM_THREADS)
    got = min(int(n), have)
    if got < n:
        warnings.warn(f"ran on {got} numba thread(s), not the {n} the test names: this machine gives numba {have}",
                      stacklevel=2)
    numba.set_num_threads(got)
    return got


def invoke(cli, prog: str, args: list[str]):
    """Run a stage command through the shared error policy, as the console script does.

    Returns (exit_code, stdout, stderr).
    """
    import contextlib
    import io
    import sys

    from beakplanter.cli import run

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        old_argv = sys.argv
        sys.argv = [prog, *args]
        try:
            code = run(cli, prog, args)
        finally:
            sys.argv = old_argv
    return code, out.getvalue(), err.getvalue()
