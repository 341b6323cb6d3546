"""The `navplan` command line: the user's tools, registered from a table of modules, each of which
gives its command's arguments and its `run` (`navplan.evaluation.cli.commands.Command`). The paper's studies and
the benches are not here: they run as `python -m experiments.<study>`.

Exit codes are `navplan.evaluation.cli.commands`': 0 done, 1 a file or scene failed, 2 a usage error.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from navplan.core.fingerprint import code_identity
from navplan.evaluation.cli.commands import Command, execute

COMMANDS: dict[str, str] = {
    "score": "navplan.evaluation.score_files",
    "score-vocab": "navplan.evaluation.score_vocab",
    "benchmark": "navplan.evaluation.cli.benchmark_command",
    "check-data": "navplan.evaluation.check_data",
    "generate": "navplan.evaluation.generate",
    "render": "navplan.evaluation.render",
    "build-store": "navplan.evaluation.build_store",
    "analyze": "navplan.evaluation.cli.analyze_command",
    "train-il": "navplan.evaluation.cli.train_commands:TRAIN_IL",
    "train-rl": "navplan.evaluation.cli.train_commands:TRAIN_RL",
    "train-scorer": "navplan.evaluation.cli.train_commands:TRAIN_SCORER",
}
"""command name -> the module holding its `COMMAND` (or `module:NAME` where one module holds several)."""


def load_command(location: str) -> Command:
    module, _, name = location.partition(":")
    return getattr(importlib.import_module(module), name or "COMMAND")


class _Version(argparse.Action):
    """`--version`: the package version and commit, looked up only when asked for."""

    def __init__(
        self,
        option_strings,
        dest=argparse.SUPPRESS,
        default=argparse.SUPPRESS,
        help="show the version and commit, then exit",
    ):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        identity = code_identity()
        print(f"navplan {identity['navplan']} (commit {identity['commit'] or 'unknown'})")
        parser.exit()


def build_parser(selected: str | None = None) -> tuple[argparse.ArgumentParser, dict[str, tuple[str, Command]]]:
    """The parser, and every name (aliases included) -> (its command's name, the command). Only the
    `selected` command's arguments are built (some import torch to read a config's fields); every
    command's help is listed."""
    parser = argparse.ArgumentParser(prog="navplan", description="NAVSIM-faithful scoring, scenes and planners.")
    parser.add_argument("--version", action=_Version)
    parser.add_argument(
        "--debug", action="store_true", help="on an error, show its full traceback instead of its one-line message"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    by_name = {}
    for name, location in COMMANDS.items():
        command = load_command(location)
        names = (name, *command.aliases)
        subparser = sub.add_parser(name, help=command.help, description=command.help, aliases=list(command.aliases))
        if selected in names:
            command.arguments(subparser)
        by_name.update({alias: (name, command) for alias in names})
    return parser, by_name


def main(argv: list[str] | None = None) -> int:
    if "" not in sys.path and os.getcwd() not in sys.path:
        # the console script, as `python -m` would: a user's package:Name imports from the folder it
        # runs in (spawned workers inherit sys.path)
        sys.path.append(os.getcwd())
    words = sys.argv[1:] if argv is None else argv
    parser, by_name = build_parser(next((word for word in words if not word.startswith("-")), None))
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:  # argparse: usage errors (2), --help and --version (0)
        return int(exit_.code or 0)
    name, command = by_name[args.command]
    if args.debug:
        os.environ["NAVPLAN_DEBUG"] = "1"
    return execute(f"navplan {name}", command, args)
