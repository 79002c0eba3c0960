"""The ``mavplan`` command line: one subcommand per stage of the flow.

Exit status: 0 success, 1 a failure of the job (solver, link, verification),
2 bad input or usage.  Bad input prints one line per problem (key path, value,
expectation) and never a traceback.

Each command parses its options, calls one function of the stage's module and
prints; the work itself lives in the modules.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click
from rich.console import Console

from mavplan.errors import InputError, JobError

console = Console(stderr=False, highlight=False)
err_console = Console(stderr=True, highlight=False)


class _Group(click.Group):
    """Turns InputError into exit 2 and JobError into exit 1, with plain messages."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except InputError as exc:
            for line in exc.render().splitlines():
                err_console.print(f"[red]error:[/red] {line}", markup=True, highlight=False)
            ctx.exit(2)
        except JobError as exc:
            err_console.print(f"[red]failed:[/red] {exc}", markup=True, highlight=False)
            ctx.exit(1)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="mavplan")
def cli() -> None:
    """Plan robust anti-jamming UAV trajectories and fly them as MAVLink missions."""


def main() -> None:  # console-script entry point
    cli(prog_name="mavplan")


if __name__ == "__main__":  # pragma: no cover
    main()
