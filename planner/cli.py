"""The ``stmplan`` command line.

Each sub-command lives in ``planner.commands.<name>`` and defines
``register(subparsers)``, which adds its parser and sets ``func(args) -> int``.
Errors print one line ``stmplan: error: ...`` and exit non-zero; set
``STMPLAN_DEBUG=1`` to see the traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

__all__ = ["main", "build_parser", "COMMANDS"]

#: Sub-command modules in the order ``stmplan --help`` lists them.
COMMANDS = ("maze", "solve", "export", "import", "reduce", "study", "extract", "plan", "evaluate", "animate", "figures", "reproduce")
#: Sub-commands whose module name differs (``import`` is a Python keyword).
_MODULES = {"import": "import_model"}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, as argparse does, without the usage block
        self.exit(2, f"stmplan: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available sub-command."""
    parser = _Parser(prog="stmplan", description="Model-based planning with policy-invariant state reduction.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"planner.commands.{_MODULES.get(name, name)}")
        except ModuleNotFoundError as exc:
            if exc.name == f"planner.commands.{_MODULES.get(name, name)}":
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``stmplan``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("stmplan: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `stmplan maze | head`: the reader left, nothing to report
        try:
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - keep the interpreter's final flush quiet
        except OSError:
            pass
        return 0
    except Exception as exc:  # noqa: BLE001 - the CLI's boundary: one line, no traceback
        if os.environ.get("STMPLAN_DEBUG"):
            raise
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        kind = "" if isinstance(exc, (ValueError, OSError, LookupError)) else f"{type(exc).__name__}: "
        print(f"stmplan: error: {kind}{msg}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
