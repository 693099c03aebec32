"""SIGTERM and Ctrl-C during ``stmplan extract``: it stops at once, keeps the shards, says how to resume; with a
local Dask cluster too, Ctrl-C sent to the whole process group (as a terminal does) and a signal during the
cluster's start; a signal while the command's module is imported."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from models import interrupts
from models.io import load_model
from models.transition import models_equal
from tests.helpers import ROOT
from tests.helpers.processes import ProcessTree


def _extract(args, tmp_path, system="tests.helpers.toy_system:Walker", **kw):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "planner.cli", "extract", system, *args], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


@pytest.mark.parametrize(("sig", "code", "name"), [(signal.SIGTERM, 143, "SIGTERM"), (signal.SIGINT, 130, "Ctrl-C")])
def test_a_signal_stops_the_extractor_keeps_its_shards_and_says_how_to_resume(tmp_path, sig, code, name):
    args = ["--size", "12", "--delay", "0.01", "-o", "w.npz", "--workers", "2", "--no-progress"]
    proc = _extract(args, tmp_path)
    shards = tmp_path / "w.npz.shards"
    deadline = time.monotonic() + 60
    while not list(shards.glob("shard-*.json")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert list(shards.glob("shard-*.json")), "no shard within 60 s"
    t0 = time.monotonic()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    stopped = time.monotonic() - t0
    assert proc.returncode == code and stopped < 2.0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"stmplan: interrupted by {name}") and "Traceback" not in err
    assert "resume with: stmplan extract tests.helpers.toy_system:Walker" in lines[0] and "--resume" in lines[0]
    assert not (tmp_path / "w.npz").exists() and list(shards.glob("shard-*.json"))
    again = _extract(args + ["--resume"], tmp_path)
    assert again.wait(timeout=120) == 0, again.stderr.read()
    ref = _extract(["--size", "12", "-o", "ref.npz", "--workers", "1", "--no-progress"], tmp_path)
    assert ref.wait(timeout=120) == 0
    assert models_equal(load_model(tmp_path / "w.npz"), load_model(tmp_path / "ref.npz"), ignore_meta=("run",))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ref.npz", "w.npz"]  # shards and locks gone


@pytest.mark.parametrize("when", ["during the run", "during the cluster's start"])
def test_ctrl_c_to_the_process_group_stops_a_dask_run_in_one_line(tmp_path, when):
    """Found faults: Dask's workers printed KeyboardInterrupt tracebacks on Ctrl-C (they now run under a host
    process in a session of its own), a signal during the cluster's start left a cluster that Dask's exit hook
    failed to close (a traceback, up to 10 s), and the close of an interrupted run logged a traceback for each task
    in flight."""
    args = ["--size", "7", "--delay", "0.01", "-o", "w.npz", "--dask-workers", "2", "--no-progress", "--chunk-size", "4"]
    proc = _extract(args, tmp_path, start_new_session=True)
    tree = ProcessTree(proc.pid)
    deadline = time.monotonic() + 60
    shards = tmp_path / "w.npz.shards"
    if when == "during the run":
        while not list(shards.glob("shard-*.json")) and time.monotonic() < deadline:
            time.sleep(0.02)
    else:  # the cluster's host process is there, its workers are not up yet
        while not tree.seen and time.monotonic() < deadline:
            time.sleep(0.005)
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    stopped = time.monotonic() - t0
    tree.stop()
    lines = err.strip().splitlines()
    assert proc.returncode == 130 and stopped < 2.0, (proc.returncode, stopped, err)
    assert len(lines) == 1 and lines[0].startswith("stmplan: interrupted by Ctrl-C"), err
    deadline = time.monotonic() + 5  # the cluster's host finishes its start, then closes it: no process stays
    while tree.alive_now() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not tree.alive_now()


def test_a_signal_while_the_command_is_imported_is_answered_in_one_line(monkeypatch, capsys):
    from planner import cli

    def interrupted(*a, **k):
        raise KeyboardInterrupt(cli.SIGTERM_INTERRUPT)

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["extract", "tests.helpers.toy_system:Walker", "-o", "x.npz"]) == 143
    assert capsys.readouterr().err == "stmplan: interrupted by SIGTERM\n"


def test_a_sigterm_while_the_pool_forks_its_workers_is_not_lost(tmp_path):
    """Found by the fault campaign (``stmplan reproduce --workers 108``): the interrupt raised in ``os.fork``'s
    after-fork hooks is ignored ("Exception ignored in: _releaseLock"), so the run went on to its end."""
    from tests.helpers.processes import children

    proc = _extract(["--size", "7", "--delay", "0.01", "-o", "w.npz", "--workers", "32", "--no-progress"], tmp_path)
    deadline = time.monotonic() + 60
    while len(children(proc.pid)) < 3 and time.monotonic() < deadline:
        time.sleep(0.001)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.count("\n") == 1 and err.startswith("stmplan: interrupted by SIGTERM"), err
    assert not (tmp_path / "w.npz").exists()


def test_deferred_signals_act_once_the_block_is_done():
    from models.extract.workers import deferred_signals

    got = []
    previous = signal.signal(signal.SIGTERM, lambda s, f: got.append(s))
    try:
        with deferred_signals():
            signal.raise_signal(signal.SIGTERM)
            signal.raise_signal(signal.SIGTERM)
            assert got == []
        assert got == [signal.SIGTERM]
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_ctrl_c_in_code_run_by_a_string_exec_still_exits_130_under_python_m(tmp_path):
    """Found by the fault campaign (Ctrl-C 0.1-0.2 s after the start): `python -m planner.cli` printed the line,
    then ended killed by SIGINT (-2). A Ctrl-C inside a string exec (a dataclass being built during an import) sets
    CPython's "unhandled KeyboardInterrupt" flag, which `python -m` honours at exit even when it was handled."""
    (tmp_path / "ctrl_c_main.py").write_text(
        "from planner import cli\n"
        "def interrupted(*a, **k):\n"
        "    exec('raise KeyboardInterrupt')  # what Ctrl-C does inside a dataclass's generated code\n"
        "cli.build_parser = interrupted\n"
        "raise SystemExit(cli.main(['maze']))\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    proc = subprocess.run([sys.executable, "-m", "ctrl_c_main"], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 130 and proc.stderr == "stmplan: interrupted by Ctrl-C\n", (proc.returncode, proc.stderr)


def test_ctrl_c_that_a_library_turns_into_another_error_is_still_the_interruption(monkeypatch, capsys):
    """Found by the fault campaign (Ctrl-C 40 ms after the start): numpy's import turned the KeyboardInterrupt into
    ``ImportError: ... PyCapsule_Import could not import module "datetime"``, shown as an internal error."""
    from planner import cli

    def importing(*a, **k):
        try:
            signal.raise_signal(signal.SIGINT)
        except KeyboardInterrupt:
            raise ImportError('PyCapsule_Import could not import module "datetime"') from None

    monkeypatch.setattr(cli, "build_parser", importing)
    before = signal.getsignal(signal.SIGINT)  # Python's default, or SIG_IGN when the suite runs in the background
    assert cli.main(["extract", "tests.helpers.toy_system:Walker", "-o", "x.npz"]) == 130
    assert capsys.readouterr().err == "stmplan: interrupted by Ctrl-C\n"
    assert signal.getsignal(signal.SIGINT) is before  # the handlers are given back


def test_an_interrupt_a_library_swallows_is_raised_again_after_it(monkeypatch):
    """A found fault: CasADi turned a SIGTERM inside IPOPT into a failed solve, and `stmplan reproduce` went on."""
    def cli_handler(signum, frame):  # what the CLI installs: SIGTERM as a KeyboardInterrupt
        raise KeyboardInterrupt(interrupts.SIGTERM_INTERRUPT)

    previous = signal.signal(signal.SIGTERM, cli_handler)
    try:
        with pytest.raises(KeyboardInterrupt) as caught:
            with interrupts.interrupts_kept():
                try:  # the library: its callback raised, it caught, it returned a status
                    signal.raise_signal(signal.SIGTERM)
                except KeyboardInterrupt:
                    pass
        assert caught.value.args == (interrupts.SIGTERM_INTERRUPT,)
        assert signal.getsignal(signal.SIGTERM) is cli_handler  # the handler is put back
        with interrupts.interrupts_kept():  # no signal: nothing raised
            pass
        with pytest.raises(RuntimeError):  # another error without a signal stays itself
            with interrupts.interrupts_kept():
                raise RuntimeError("solver failed")
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_a_sigterm_during_a_casadi_refinement_stops_it():
    """The real solver: a SIGTERM raised from inside IPOPT's iterations ends refine() with KeyboardInterrupt."""
    import casadi as ca

    def cli_handler(signum, frame):
        raise KeyboardInterrupt(interrupts.SIGTERM_INTERRUPT)

    x = ca.MX.sym("x")
    calls = []

    class Term(ca.Callback):  # an objective whose third evaluation receives the signal
        def __init__(self):
            ca.Callback.__init__(self)
            self.construct("term", {"enable_fd": True})

        def eval(self, arg):
            calls.append(1)
            if len(calls) == 3:
                signal.raise_signal(signal.SIGTERM)
            return [(arg[0] - 1) ** 2]

    f = Term()
    solver = ca.nlpsol("s", "ipopt", {"x": x, "f": f(x)}, {"print_time": False, "ipopt.print_level": 0,
                                                             "ipopt.hessian_approximation": "limited-memory"})
    previous = signal.signal(signal.SIGTERM, cli_handler)
    try:
        with pytest.raises(KeyboardInterrupt) as caught:
            with interrupts.interrupts_kept():
                try:
                    solver(x0=5.0)
                except RuntimeError:  # CasADi may also raise its own error for the aborted callback
                    pass
        assert caught.value.args == (interrupts.SIGTERM_INTERRUPT,)
        assert len(calls) < 50  # the solve stopped early
    finally:
        signal.signal(signal.SIGTERM, previous)
