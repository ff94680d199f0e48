"""`exo`: the offline command-line tool of the rig.

Each subcommand lives in its own module, which provides

    HELP: str                                   one line for `exo --help`
    add_arguments(parser: argparse.ArgumentParser) -> None
    run(args: argparse.Namespace, progress: Callable[[str], None]) -> dict

`run` returns the summary of what it did as a JSON-serialisable dict. `exo CMD --json`
prints that summary as one JSON object on stdout (progress goes to stderr); without
--json it is printed for a person. A user error (bad file, bad option) is raised as
`CliError` and ends the command with exit code 2 and a one-line message.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
from typing import Any, Callable

# subcommand -> module implementing it (imported only when that subcommand runs)
SUBCOMMANDS = {
    "simulate": "exo_tools.simulate_cmd",
    "replay": "exo_tools.replay_cmd",
    "identify": "exo_tools.identify_cmd",
    "bag": "exo_tools.bag_cmd",
}


class CliError(Exception):
    """A problem with the user's input: reported in one line, exit code 2."""


def load_cli_config(args: argparse.Namespace, preset: dict | None = None,
                    hint: Callable[[Exception], str] | None = None) -> tuple:
    """The config of a subcommand: ``args.config`` (None = the project's default.yaml),
    then ``preset`` (dotted key -> value, from the subcommand's own options) and
    ``args.overrides`` (``--set KEY=VALUE``, applied last), validated once.

    Returns (absolute path, Config, the --set overrides as a dict). Raises CliError naming
    the file, key or option at fault; ``hint(err)`` may add advice to a bad override."""
    from exo_rig.config import (ConfigError, default_config_path, load_config,
                                parse_override, with_overrides)

    path = args.config
    try:
        if path is None:
            path = default_config_path("default.yaml")
        elif not os.path.isfile(path):
            raise CliError(f"config file {path!r} not found" if not os.path.exists(path)
                           else f"config {path!r} is not a file")
        cfg = load_config(path)
    except ConfigError as err:
        raise CliError(f"bad config: {err}") from None
    sets = {}
    for text in args.overrides:
        try:
            key, value = parse_override(text)
        except ConfigError as err:
            raise CliError(f"--set: {err}") from None
        sets[key] = value
    overrides = {**(preset or {}), **sets}
    if overrides:
        try:
            cfg = with_overrides(cfg, overrides)
        except ConfigError as err:
            raise CliError(f"bad override: {err}{hint(err) if hint else ''}") from None
    return os.path.abspath(path), cfg, sets


def _load(name: str):
    return importlib.import_module(SUBCOMMANDS[name])


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="exo",
        description="Offline tools of the PMA exoskeleton rig: simulate the paper's experiment, "
        "replay bags through the model, identify parameters, inspect and recover bags.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMANDS:
        try:
            module = _load(name)
        except ModuleNotFoundError as err:
            if err.name != SUBCOMMANDS[name]:
                raise
            continue  # not built yet
        cmd = sub.add_parser(name, help=module.HELP, description=module.__doc__,
                             formatter_class=argparse.RawDescriptionHelpFormatter)
        cmd.add_argument("--json", action="store_true",
                         help="print the summary as one JSON object on stdout (progress on stderr)")
        module.add_arguments(cmd)
        cmd.set_defaults(_module=module)
    return parser


def _print_human(summary: Any, indent: int = 0) -> None:
    pad = "  " * indent
    if isinstance(summary, dict):
        for key, value in summary.items():
            if isinstance(value, (dict, list)) and value:
                print(f"{pad}{key}:")
                _print_human(value, indent + 1)
            else:
                print(f"{pad}{key}: {_fmt(value)}")
    elif isinstance(summary, list):
        for item in summary:
            if isinstance(item, (dict, list)):
                print(f"{pad}-")
                _print_human(item, indent + 1)
            else:
                print(f"{pad}- {_fmt(item)}")
    else:
        print(f"{pad}{_fmt(summary)}")


def _fmt(value: Any) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def progress(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    try:
        summary = args._module.run(args, progress)
    except CliError as err:
        print(f"exo {args.command}: error: {err}", file=sys.stderr)
        return 2
    if args.json:
        json.dump(summary, sys.stdout, allow_nan=False, default=str)
        sys.stdout.write("\n")
    else:
        _print_human(summary)
    return 0


if __name__ == "__main__":
    # Run as `python -m exo_tools.cli`: this file is then `__main__`, and the subcommands
    # raise exo_tools.cli.CliError, a class of the imported module, not of this copy.
    from exo_tools.cli import main as _main
    sys.exit(_main())
