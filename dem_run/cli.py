"""The `dem-run` command."""

from beakplanter import cli as opts


@opts.group("dem-run")
def cli():
    """dem-run: stage of the beakplanter toolchain (see the README)."""


main = opts.entry(cli, "dem-run")
