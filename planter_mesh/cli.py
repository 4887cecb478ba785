"""The `planter-mesh` command."""

import click

from beakplanter import __version__
from beakplanter import cli as opts


@click.command("planter-mesh", context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="planter-mesh", message="%(prog)s %(version)s")
@opts.common
def cli():
    """Build a watertight duckbill planter STL from a beak profile (see the README)."""
    raise click.UsageError("not implemented yet")


main = opts.entry(cli, "planter-mesh")
