"""A command-line command as data: its help, its arguments and its `run`, kept in the module that does
the work; `navplan` (`evaluation.cli`) registers the user's tools from a table of them and every study
in `experiments/` runs one with `run_command`, so both share the options' parsers and the exit codes.

Exit codes: 0 when everything was done; 1 when a file or scene failed (the rest are processed and
the reasons printed) or an output refused this run; 2 for usage errors (a bad option value, a
path or a name that does not exist). Bad input never prints a traceback; `NAVPLAN_DEBUG=1` shows one.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from navplan.core.atomic import strict_json
from navplan.core.fingerprint import OutputLocked
from navplan.core.object_spec import SpecError, UserCodeError
from navplan.data.scene_source import UnknownSceneError
from navplan.scoring.traffic.parameters import TRAFFIC_AGENTS

USAGE_ERRORS = (SpecError, FileNotFoundError, UnknownSceneError)
"""Arguments that name nothing that exists (a policy, a path, a scene token) or a config that cannot
be built: exit 2, like argparse's own usage errors."""
INPUT_ERRORS = (ValueError, KeyError, TypeError, OSError, OutputLocked, UserCodeError)
"""Bad files, scenes or outputs held by another run, each raised with a message that names it: exit 1."""
SCENES_HELP = (
    "split name, highway-N, a data folder (AV2, NAVSIM), JSON file or folder, .npz store, or package.module:Name"
)


@dataclass(frozen=True)
class Command:
    help: str
    arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    aliases: tuple[str, ...] = ()


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def add_traffic_agents_argument(parser: argparse.ArgumentParser, default_help: str = "non_reactive") -> None:
    """`--traffic-agents`: the traffic v2 plans are scored among (NAVSIM v2.2's policies)."""
    parser.add_argument(
        "--traffic-agents",
        choices=TRAFFIC_AGENTS,
        default=None,
        help="v2: agents replay their logs (non_reactive) or vehicles follow their lanes with IDM and react to "
        f"the plan (reactive, NAVSIM v2.2's policy); default: {default_help}",
    )


def json_object(text: str) -> dict:
    from navplan.evaluation.cli.config_arguments import parse_json

    return parse_json(text, dict, "a JSON object")


def add_scenes_argument(
    parser: argparse.ArgumentParser, default: str | None = "synthetic-test", nargs: str | None = None
) -> None:
    """`--scenes SPEC`: how every command names its scenes (`sources.catalog.open_source` reads it)."""
    parser.add_argument(
        "--scenes", default=default, required=default is None, nargs=nargs, metavar="SPEC", help=SCENES_HELP
    )


def print_json(value) -> None:
    """One line of strict JSON (NaN and inf as null)."""
    print(json.dumps(strict_json(value), allow_nan=False, default=str))


def config_or_usage_error(build: Callable):
    """A training config from the options; a field it refuses is a usage error."""
    try:
        return build()
    except (TypeError, ValueError) as error:
        raise SpecError(str(error)) from None


def pairs(planners: Sequence[str], command: str) -> list[tuple[str, str]]:
    """FAST SLOW [FAST SLOW ...] planner folders as one pair per seed."""
    if len(planners) % 2:
        raise SpecError(f"{command} needs FAST SLOW pairs: an even number of planner folders")
    return list(zip(planners[::2], planners[1::2], strict=False))


def results_only_on_stdout() -> None:
    """Send library log lines to stderr, so that a command's stdout carries its results (JSON lines)
    alone. TorchRL logs INFO to stdout: redirected here if it is imported, and through the
    environment for an import to come, this process's or a spawned worker's."""
    os.environ.setdefault("TORCHRL_CONSOLE_STREAM", "stderr")
    for handler in logging.getLogger("torchrl").handlers:
        if type(handler) is logging.StreamHandler:  # its console handler, on stdout by default (not a subclass)
            handler.setStream(sys.__stderr__)  # the process's own: a replaced sys.stderr may be closed later


def execute(name: str, command: Command, args: argparse.Namespace) -> int:
    """Run a parsed command, bad input turned into its exit code and a one-line message."""
    results_only_on_stdout()
    try:
        return command.run(args)
    except BrokenPipeError as error:  # piped into `head`, which has read enough: stop quietly, as Unix tools do
        if not _stdout_reader_gone():
            return _fail(name, error, 1)  # another pipe (a worker's) broke: that is an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # the interpreter's last flush must not fail
        return 0
    except USAGE_ERRORS as error:
        return _fail(name, error, 2)
    except INPUT_ERRORS as error:
        return _fail(name, error, 1)


def run_command(command: Command, argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """One command as a whole program (`python -m experiments.<study>`)."""
    parser = argparse.ArgumentParser(prog=prog, description=command.help)
    command.arguments(parser)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:  # argparse: usage errors (2) and --help (0)
        return int(exit_.code or 0)
    return execute(prog or "command", command, args)


def _stdout_reader_gone() -> bool:
    """Whether stdout is a pipe whose reading end is closed (poll reports an error on its write end)."""
    import select

    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(events & select.POLLERR for _, events in poller.poll(0))
    except (OSError, ValueError, AttributeError):  # no poll, or stdout replaced by something without a file
        return False


def _fail(name: str, error: Exception, code: int) -> int:
    if os.environ.get("NAVPLAN_DEBUG"):
        raise error
    print(f"{name}: error: {error}", file=sys.stderr)
    return code
