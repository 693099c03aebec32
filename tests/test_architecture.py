"""The layering of docs/architecture.md (import-linter contracts) and the heavy-import wall."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _lint_imports() -> str:
    exe = Path(sys.executable).with_name("lint-imports")
    if exe.exists():
        return str(exe)
    found = shutil.which("lint-imports")
    if found is None:
        pytest.fail("import-linter is not installed (it is part of the 'test' extra)")
    return found


def test_import_linter_contracts_hold():
    res = subprocess.run([_lint_imports(), "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.mark.parametrize(
    "statement",
    ["import models", "import planner", "import reduction", "import models.maze",
     "import models.scara", "import models.tables", "import models.export",
     "from planner.cli import build_parser; build_parser()"],
)
def test_importing_the_light_layers_loads_no_heavy_dependency(statement):
    code = (
        f"import sys\n{statement}\n"
        "heavy = [m for m in ('pydrake', 'casadi', 'matplotlib', 'stormpy', 'dask', 'distributed', 'pandas', 'pyarrow')\n"
        "         if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "", f"{statement!r} loaded {res.stdout.strip()}"


def _commands() -> list[str]:
    from planner.commands import COMMANDS

    return list(COMMANDS)


@pytest.mark.parametrize("command", _commands())
def test_every_command_help_loads_no_heavy_dependency(command):
    # `stmplan COMMAND --help` builds that command's parser (its module imported) and prints: no numba (imported
    # only where a kernel is called), nor any other heavy dependency.
    code = (
        "import contextlib, io, sys\n"
        "from planner.cli import build_parser\n"
        f"argv = [{command!r}, '--help']\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try:\n"
        "        build_parser(argv[0], argv).parse_args(argv)\n"
        "    except SystemExit:\n"
        "        pass\n"
        "heavy = [m for m in ('numba', 'pydrake', 'casadi', 'matplotlib', 'gymnasium', 'stormpy', 'dask', 'tqdm')"
        " if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "", f"stmplan {command} --help loaded {res.stdout.strip()}"
