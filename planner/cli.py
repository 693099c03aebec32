"""The ``stmplan`` command line.

Each sub-command lives in ``planner.commands.<name>`` and defines
``register(subparsers)``, which adds its parser and sets ``func(args) -> int``; only the module of
the command that runs is imported (``stmplan --help`` lists them from ``planner.commands.COMMANDS``).
Errors print one line ``stmplan: error: ...`` and exit non-zero; set
``STMPLAN_DEBUG=1`` to see the traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

from models.errors import StmplanError
from planner.commands import COMMANDS, MODULES

__all__ = ["main", "build_parser", "command_of", "SIGTERM_INTERRUPT"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, as argparse does, without the usage block
        self.exit(2, f"stmplan: error: {message}\n")


def command_of(argv: list[str]) -> str | None:
    """The sub-command named on a command line (its first word that is a command), or None."""
    for a in argv:
        if a in COMMANDS:
            return a
        if not a.startswith("-"):
            return None  # an unknown word: argparse names it
    return None


def build_parser(command: str | None = None, argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser: every sub-command listed, ``command``'s arguments in full (its module imported).

    ``argv`` is handed to the command's ``register`` (``stmplan extract`` adds the named system's arguments).

    The other sub-commands are listed from :data:`planner.commands.COMMANDS` without importing their modules,
    so that ``stmplan --help`` answers at once.
    """
    parser = _Parser(prog="stmplan", description="Model-based planning with policy-invariant state reduction.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, text in COMMANDS.items():
        if name == command:
            importlib.import_module(f"planner.commands.{MODULES.get(name, name)}").register(sub, argv or ())
        else:
            sub.add_parser(name, help=text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``stmplan``; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    previous = signal.signal(signal.SIGTERM, _terminated)
    try:  # the parser imports the command's module: a signal then is answered like one during the run
        args = build_parser(command_of(argv), argv).parse_args(argv)
        args.argv = argv
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM: stop now, say how to go on
        term = exc.args[:1] == (SIGTERM_INTERRUPT,)
        hint = getattr(exc, "hint", "")
        print(f"stmplan: interrupted by {'SIGTERM' if term else 'Ctrl-C'}" + (f"; {hint}" if hint else ""),
              file=sys.stderr)
        return 143 if term else 130
    except BrokenPipeError:  # e.g. `stmplan maze | head`: the reader left, nothing to report
        try:
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - keep the interpreter's final flush quiet
        except OSError:
            pass
        return 0
    except (StmplanError, OSError) as exc:  # bad input, bad options, a file or disk problem: one line
        if os.environ.get("STMPLAN_DEBUG"):
            raise
        print(f"stmplan: error: {_first_line(exc)}", file=sys.stderr)
        return 1
    except Exception as exc:  # noqa: BLE001 - a bug: still one line, named as such, with the way to see more
        if os.environ.get("STMPLAN_DEBUG"):
            raise
        print(f"stmplan: error: internal error {type(exc).__name__}: {_first_line(exc)} (STMPLAN_DEBUG=1 shows "
              f"the traceback)", file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)


#: The argument of the KeyboardInterrupt that SIGTERM raises (Ctrl-C's has none).
SIGTERM_INTERRUPT = "SIGTERM"


def _terminated(signum, frame) -> None:
    """SIGTERM as Ctrl-C: a KeyboardInterrupt in the main thread, so that every ``finally`` runs."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM ends the process at once
    raise KeyboardInterrupt(SIGTERM_INTERRUPT)


def _first_line(exc: BaseException) -> str:
    text = str(exc)
    return text.splitlines()[0] if text.strip() else type(exc).__name__

if __name__ == "__main__":
    sys.exit(main())
