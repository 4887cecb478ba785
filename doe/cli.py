"""The `doe` command."""

from beakplanter import cli as opts


@opts.group("doe")
def cli():
    """doe: stage of the beakplanter toolchain (see the README)."""


main = opts.entry(cli, "doe")
