"""The `beakfit` command."""

from beakplanter import cli as opts


@opts.group("beakfit")
def cli():
    """beakfit: stage of the beakplanter toolchain (see the README)."""


main = opts.entry(cli, "beakfit")
