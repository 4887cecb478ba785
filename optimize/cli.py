"""The `optimize` command."""

from beakplanter import cli as opts


@opts.group("optimize")
def cli():
    """optimize: stage of the beakplanter toolchain (see the README)."""


main = opts.entry(cli, "optimize")
