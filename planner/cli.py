"""The ``stmplan`` command line.

Each sub-command lives in ``planner.commands.<name>`` and defines
``register(subparsers)``, which adds its parser and sets ``func(args) -> int``; only the module of
the command that runs is imported (``stmplan --help`` lists them from ``planner.commands.COMMANDS``).
Errors print one line ``stmplan: error: ...`` and exit non-zero; set
``STMPLAN_DEBUG=1`` to see the traceback.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import os
import signal
import sys

from models.errors import StmplanError
from models.interrupts import SIGTERM_INTERRUPT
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
    signalled: list[int] = []  # what a library turned a KeyboardInterrupt into is still the interruption
    previous = {sig: signal.signal(sig, functools.partial(_interrupt, signalled)) for sig in (signal.SIGINT,
                                                                                             signal.SIGTERM)}
    try:  # the parser imports the command's module: a signal then is answered like one during the run
        args = build_parser(command_of(argv), argv).parse_args(argv)
        args.argv = argv
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM: stop now, say how to go on
        return _interrupted(exc.args[:1] == (SIGTERM_INTERRUPT,), getattr(exc, "hint", ""))
    except BrokenPipeError:  # e.g. `stmplan maze | head`: the reader left, nothing to report
        try:
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - keep the interpreter's final flush quiet
        except OSError:
            pass
        return 0
    except Exception as exc:  # noqa: BLE001 - one line whatever it is
        if signalled and not os.environ.get("STMPLAN_DEBUG"):  # e.g. numpy's import made Ctrl-C an ImportError
            return _interrupted(signalled[0] == signal.SIGTERM, "")
        if os.environ.get("STMPLAN_DEBUG"):
            raise
        if isinstance(exc, (StmplanError, OSError)):  # bad input, bad options, a file or disk problem
            print(f"stmplan: error: {_first_line(exc)}", file=sys.stderr)
        else:  # a bug: still one line, named as such, with the way to see more
            print(f"stmplan: error: internal error {type(exc).__name__}: {_first_line(exc)} (STMPLAN_DEBUG=1 shows "
                  f"the traceback)", file=sys.stderr)
        return 1
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)




def _interrupt(signalled: list[int], signum, frame) -> None:
    """Ctrl-C, and SIGTERM as Ctrl-C: a KeyboardInterrupt in the main thread, so that every ``finally`` runs."""
    signalled.append(signum)
    if signum == signal.SIGTERM:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM ends the process at once
        raise KeyboardInterrupt(SIGTERM_INTERRUPT)
    raise KeyboardInterrupt


def _interrupted(term: bool, hint: str) -> int:
    """The one line of an interrupted run; its exit status (143 for SIGTERM, 130 for Ctrl-C)."""
    # A Ctrl-C that lands in code run by a string exec (a dataclass or namedtuple being built while a module is
    # imported) sets CPython's "unhandled KeyboardInterrupt" flag even though it is handled here; under
    # `python -m` the process then ends killed by SIGINT (-2), not with 130. A string exec resets the flag.
    exec("")  # noqa: S102
    print(f"stmplan: interrupted by {'SIGTERM' if term else 'Ctrl-C'}" + (f"; {hint}" if hint else ""), file=sys.stderr)
    return 143 if term else 130


def _first_line(exc: BaseException) -> str:
    text = str(exc)
    return text.splitlines()[0] if text.strip() else type(exc).__name__

if __name__ == "__main__":
    sys.exit(main())
