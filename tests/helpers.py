"""Helpers for running stage commands in-process."""

from __future__ import annotations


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
