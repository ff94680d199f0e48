"""`exo`: the offline command-line tool of the rig.

Each subcommand lives in its own module, which provides

    HELP: str                                   one line for `exo --help`
    add_arguments(parser: argparse.ArgumentParser) -> None
    run(args: argparse.Namespace, progress: Callable[[str], None]) -> dict

`run` returns the summary of what it did as a JSON-serialisable dict (or None when it
printed its output as it went, as `exo monitor` does). `exo CMD --json`
prints that summary as one JSON object on stdout (progress goes to stderr); without
--json it is printed for a person. A user error (bad file, bad option) is raised as
`CliError` and ends the command with exit code 2 and a one-line message.

Every output path is declared with `add_output_option` and checked by `main` before the
subcommand runs. A reader that closes stdout early (`exo bag info BAG | head`) ends the
command quietly.
"""
from __future__ import annotations

import argparse
import functools
import importlib
import json
import math
import os
import sys
from collections.abc import Callable

# `exo NAME` runs the module exo_tools.NAME_cmd (all imported when the parser is built)
SUBCOMMANDS = ("simulate", "replay", "identify", "bag", "monitor", "sweep")


class CliError(Exception):
    """A problem with the user's input: reported in one line, exit code 2 (a subclass may
    set another ``exit_code``, e.g. 1 for "nothing found")."""

    exit_code = 2


def load_cli_config(args: argparse.Namespace, preset: dict | None = None,
                    hint: Callable[[Exception], str] | None = None) -> tuple:
    """The config of a subcommand: ``args.config`` (None = the project's default.yaml),
    then ``preset`` (dotted key -> value, from the subcommand's own options) and
    ``args.overrides`` (``--set KEY=VALUE``, applied last), validated once.

    Returns (absolute path, Config, the --set overrides as a dict). Raises CliError naming
    the file, key or option at fault; ``hint(err)`` may add advice to a bad override."""
    from exo_rig.config import ConfigError, default_config_path, load_config, parse_override, with_overrides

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
    try:
        sets = dict(parse_override(text) for text in args.overrides)
    except ConfigError as err:
        raise CliError(f"--set: {err}") from None
    overrides = {**(preset or {}), **sets}
    if overrides:
        try:
            cfg = with_overrides(cfg, overrides)
        except ConfigError as err:
            raise CliError(f"bad override: {err}{hint(err) if hint else ''}") from None
    return os.path.abspath(path), cfg, sets


def add_config_options(parser: argparse.ArgumentParser, rig_help: str) -> None:
    """--config, --set (into ``args.overrides``) and --rig, as `load_cli_config` reads them."""
    parser.add_argument("--config", metavar="FILE",
                        help="YAML configuration (default: the installed default.yaml)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="dotted config override, value read as YAML, e.g. "
                             "--set model.pma.f1_n_per_bar=540 (repeatable)")
    parser.add_argument("--rig", action=argparse.BooleanOptionalAction, default=None, help=rig_help)


def require_positive(flag: str, value: float | None) -> None:
    """CliError unless ``value`` [s] is None (not given) or a finite number > 0."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise CliError(f"{flag} must be > 0 s, got {value:g}")


def add_output_option(parser: argparse.ArgumentParser, flag: str, *, directory: bool = False,
                      suffixes: tuple = (), **kwargs) -> None:
    """Declare ``flag`` as an output path of the subcommand (``kwargs`` as for
    ``add_argument``): before ``run`` is called, `check_outputs` refuses a path that exists
    (for a ``directory``: one that is not empty) unless ``--overwrite`` is given, a parent
    directory that does not exist, and a file name without one of ``suffixes``."""
    action = parser.add_argument(flag, **kwargs)
    if "--overwrite" not in parser._option_string_actions:
        parser.add_argument("--overwrite", action="store_true",
                            help="replace existing output files (default: refuse them)")
    outputs = list(parser.get_default("_outputs") or ())
    outputs.append((flag, action.dest, directory, tuple(suffixes)))
    parser.set_defaults(_outputs=outputs)


def check_outputs(args: argparse.Namespace) -> None:
    """Apply the output rule of `add_output_option` to every declared output of ``args``;
    raises CliError naming the option and the path."""
    from pathlib import Path

    for flag, dest, directory, suffixes in getattr(args, "_outputs", ()):
        value = getattr(args, dest, None)
        if value is None:
            continue
        path = Path(value)
        parent = path.resolve().parent
        if not parent.is_dir():
            raise CliError(f"{flag} {value}: directory {parent} does not exist")
        if suffixes and path.suffix.lower() not in suffixes:
            raise CliError(f"{flag} {value}: expected a {' or '.join(suffixes)} file name")
        if not path.exists() and not path.is_symlink():
            continue
        if directory and path.is_dir() and not any(path.iterdir()):
            continue
        if directory != path.is_dir():
            raise CliError(f"{flag} {value}: exists and is not a {'directory' if directory else 'file'}")
        if not getattr(args, "overwrite", False):
            raise CliError(f"{flag} {value}: already exists; refusing to overwrite it "
                           f"(choose another path or pass --overwrite)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="exo",
        description="Offline tools of the PMA exoskeleton rig: simulate the paper's experiment, "
        "replay bags through the model, identify parameters, inspect and recover bags.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMANDS:
        module = importlib.import_module(f"exo_tools.{name}_cmd")
        cmd = sub.add_parser(name, help=module.HELP, description=module.__doc__,
                             formatter_class=argparse.RawDescriptionHelpFormatter)
        cmd.add_argument("--json", action="store_true",
                         help="print the summary as one JSON object on stdout (progress on stderr)")
        module.add_arguments(cmd)
        cmd.set_defaults(_module=module)
    return parser


def _print_human(summary: dict | list, indent: int = 0) -> None:
    """A dict as "key: value" lines, a list as "- item" lines, a nested dict or list below
    its key (an empty one in a dict: on the key's line), indented two spaces a level."""
    pad = "  " * indent
    if isinstance(summary, dict):
        for key, value in summary.items():
            if isinstance(value, (dict, list)) and value:
                print(f"{pad}{key}:")
                _print_human(value, indent + 1)
            else:
                print(f"{pad}{key}: {_fmt(value)}")
    else:
        for item in summary:
            if isinstance(item, (dict, list)):
                print(f"{pad}-")
                _print_human(item, indent + 1)
            else:
                print(f"{pad}- {_fmt(item)}")


def _fmt(value) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    progress = functools.partial(print, file=sys.stderr, flush=True)
    try:
        check_outputs(args)
        summary = args._module.run(args, progress)
    except CliError as err:
        print(f"exo {args.command}: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:   # Ctrl-C: the user's choice, not a crash (the shell's 128 + SIGINT)
        print(f"exo {args.command}: interrupted", file=sys.stderr)
        return 130
    if summary is None:   # the subcommand printed as it went
        return 0
    try:
        if args.json:
            print(json.dumps(summary, allow_nan=False, default=str))
        else:
            _print_human(summary)
        sys.stdout.flush()
    except BrokenPipeError:
        quiet_broken_pipe()
    return 0


def quiet_broken_pipe() -> None:
    """The reader of stdout went away (``| head``): what is left of the output is not
    wanted. Point stdout at /dev/null so that the interpreter's final flush stays quiet."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


if __name__ == "__main__":
    # Run as `python -m exo_tools.cli`: this file is then `__main__`, and the subcommands
    # raise exo_tools.cli.CliError, a class of the imported module, not of this copy.
    from exo_tools.cli import main as _main
    sys.exit(_main())
