"""``gcpgp-opt`` command line: one sub-command module per job under :mod:`gcpgp_opt.commands`.

Each command module defines ``add_arguments(parser)`` and ``run(args) -> int``; modules are imported only
when their command runs, so ``gcpgp-opt scenarios`` never imports torch.
Errors the user can fix (missing file, malformed scenario, unknown planner) print one line to stderr and
exit with status 2. Ctrl-C that a command does not handle itself (while its modules load, for instance) prints
one line and exits with status 130, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
from collections.abc import Sequence

COMMANDS: dict[str, tuple[str, str]] = {
    "scenarios": ("gcpgp_opt.commands.scenarios", "generate or read scenarios and print their types"),
    "render": ("gcpgp_opt.commands.render", "draw a scenario (map, route, agents, expert) to a PNG"),
    "benchmark": ("gcpgp_opt.commands.benchmark", "run planners closed/open loop and score them"),
    "compare": ("gcpgp_opt.commands.compare", "compare two saved benchmark runs scenario by scenario"),
    "train": ("gcpgp_opt.commands.train", "train a PGP / GC-PGP variant"),
    "demo": ("gcpgp_opt.commands.demo", "the closed-loop demo on the embedded synthetic suite"),
    "tune": ("gcpgp_opt.commands.tune", "tune gcpgp-opt settings with Optuna (resumable, parallel, validated)"),
}


from gcpgp_opt.errors import UserError  # noqa: E402  (re-exported: ``from gcpgp_opt.cli import UserError``)

__all__ = ["COMMANDS", "UserError", "main"]


def _interrupted(name: str, exc: KeyboardInterrupt, detail: str = "") -> int:
    """One line for a Ctrl-C (or a stop signal raised as KeyboardInterrupt) that reached the top; 128 + signal."""
    signum = int(getattr(exc, "signum", signal.SIGINT))
    how = "interrupted" if signum == signal.SIGINT else f"terminated (signal {signum})"
    print(f"gcpgp-opt{' ' + name if name else ''}: {how}{detail}", file=sys.stderr)
    return 128 + signum


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command in ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return _main(argv)
    except KeyboardInterrupt as exc:  # while the command's module loads or parses its arguments
        return _interrupted(argv[0] if argv and argv[0] in COMMANDS else "", exc, " while starting; nothing was done")


def _main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="gcpgp-opt", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        parser.print_help() if not argv or argv[0] in ("-h", "--help") else parser.error(
            f"unknown command {argv[0]!r}; choose from {', '.join(COMMANDS)}"
        )
        return 0
    name = argv[0]
    module = importlib.import_module(COMMANDS[name][0])
    cmd_parser = argparse.ArgumentParser(prog=f"gcpgp-opt {name}", description=COMMANDS[name][1])
    module.add_arguments(cmd_parser)
    args = cmd_parser.parse_args(argv[1:])
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt as exc:  # one the command did not handle itself
        return _interrupted(name, exc)
    except UserError as exc:
        print(f"gcpgp-opt {name}: error: {exc}", file=sys.stderr)
        return 2
    except (FileNotFoundError, ValueError, LookupError) as exc:
        # Every library error type for bad input derives from these (ScenarioFormatError, RouteError, ...).
        print(f"gcpgp-opt {name}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
