"""Extraction under faults: kill -9 and exact resume, no orphan workers, damaged and foreign shards,
concurrent runs, the user's files, a Dask worker killed mid-run.

All on the toy walker of ``tests/helpers/toy_system.py`` (no Drake): small boards, K = 1 or 2, a few ms of
sleep per step where a run must last long enough to be interrupted.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import distributed
import pytest

from models.errors import ModelError
from models.extract import LOCK_NAME, MANIFEST_NAME, ExtractionInterrupted, extract, file_lock
from models.io import load_model
from models.transition import TransitionModel, models_equal
from tests.helpers import ROOT
from tests.helpers.processes import alive, children, wait_for
from tests.helpers.toy_system import Walker

REPO = ROOT
SPEC = "tests.helpers.toy_system:Walker"


def _bare(m: TransitionModel) -> TransitionModel:
    meta = dict(m.meta)
    meta["run"] = {}
    return TransitionModel(m.grid, m.cells, m.actions, m.P, m.cost, m.terminal, counts=m.counts, meta=meta)


def _same(a: TransitionModel, b: TransitionModel) -> None:
    assert models_equal(_bare(a), _bare(b))


def _reference(size=5, samples=2, seed=3) -> TransitionModel:
    with ThreadPoolExecutor(2) as pool:
        return extract(Walker(size=size), samples=samples, seed=seed, executor=pool, workers=2, progress=False)


def _interrupt_at(n_shards):
    def stop(n):
        if n == n_shards:
            raise ExtractionInterrupted("test interruption")
    return stop


def _partial(shards: Path, *, size=5, samples=2, seed=3, stop=4) -> None:
    with ThreadPoolExecutor(1) as pool, pytest.raises(ExtractionInterrupted):
        extract(Walker(size=size), samples=samples, seed=seed, executor=pool, workers=1, progress=False,
                shard_dir=shards, chunk_size=4, on_shard=_interrupt_at(stop))


def _cli(*args, cwd) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen([sys.executable, "-m", "planner.cli", "extract", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


# ------------------------------------------------------------------ kill -9, orphans, locks
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_kill_9_leaves_no_worker_and_resume_gives_the_identical_model(tmp_path):
    reference = _reference(size=6)
    out = tmp_path / "m.npz"
    shards = tmp_path / "m.npz.shards"
    args = [SPEC, "-o", str(out), "--size", "6", "--samples", "2", "--seed", "3", "--workers", "2",
            "--chunk-size", "4", "--delay", "0.1", "--no-progress"]  # about 14 s: it is killed long before
    victim = _cli(*args, cwd=tmp_path)
    try:
        wait_for(lambda: shards.is_dir() and len(list(shards.glob("shard-*.json"))) >= 5, 60, "five shards")
        workers = children(victim.pid)
        assert len(workers) >= 2
        # one output, one writer: a second run on the same output, or on the same shard folder, is refused
        second = _cli(*args, cwd=tmp_path)
        third = _cli(args[0], "-o", str(tmp_path / "other.npz"), "--shard-dir", str(shards), "--resume",
                     *args[3:], cwd=tmp_path)
        for p in (second, third):
            _, err = p.communicate(timeout=60)
            assert p.returncode == 1 and err.count("\n") == 1 and "in use by another extraction" in err, err
        os.kill(victim.pid, signal.SIGKILL)
        victim.wait(timeout=10)
    finally:
        if victim.poll() is None:
            victim.kill()
    try:
        wait_for(lambda: not any(alive(w) for w in workers), 5, f"workers {workers} to exit after the kill")
    finally:  # on failure, do not leave the orphans this test made
        for w in workers:
            if alive(w):
                os.kill(w, signal.SIGKILL)
    assert not out.exists()  # the model appears only complete
    done = len(list(shards.glob("shard-*.json")))
    assert done >= 5
    # the dead run holds no lock: resume, identical to the uninterrupted run
    resumed = _cli(*args, "--resume", "--delay", "0", cwd=tmp_path)  # the delay is not part of the run's identity
    stdout, err = resumed.communicate(timeout=120)
    assert resumed.returncode == 0, err
    model = load_model(out)
    _same(reference, model)
    assert 0 < model.meta["run"]["resumed_samples"] < reference.meta["n_samples"]
    assert not shards.exists() and not (tmp_path / "m.npz.lock").exists()


class _SelfKillingWalker(Walker):
    """A walker whose simulator kills its worker process at the first step (a crashing simulator)."""

    def step(self, sim, state, action):
        os.kill(os.getpid(), signal.SIGKILL)


def test_a_killed_pool_worker_costs_only_its_chunks_and_the_model_is_the_same(tmp_path):
    """A found fault: a worker killed by SIGKILL (or the OOM killer) ended the run with BrokenProcessPool."""
    reference = _reference(size=6)
    killed = []
    before = set(children(os.getpid()))  # earlier tests' helpers (a resource tracker) are no pool workers

    def kill_a_worker(n):
        if n == 3:
            pid = sorted(set(children(os.getpid())) - before)[0]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    model = extract(Walker(size=6, delay=0.01), samples=2, seed=3, workers=2, progress=False, chunk_size=4,
                    on_shard=kill_a_worker, shard_dir=tmp_path / "s")
    assert killed and not alive(killed[0])
    _same(reference, model)
    assert model.meta["run"]["pool_restarts"] == 1 and model.meta["run"]["executor"] == "WorkerPool"


def test_a_simulator_that_kills_every_worker_fails_in_one_line_after_three_new_pools(tmp_path):
    from models.errors import ExtractionFailed

    with pytest.raises(ExtractionFailed, match="died 4 times"):
        extract(_SelfKillingWalker(), workers=2, progress=False, shard_dir=tmp_path / "s")
    proc = subprocess.run([sys.executable, "-m", "planner.cli", "extract", "tests.models.test_extract_faults:"
                           "_SelfKillingWalker", "-o", "m.npz", "--workers", "2", "--no-progress"], cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith("stmplan: error: a worker process of the extraction died 4 times")
    assert not (tmp_path / "m.npz").exists()


def test_pool_workers_ignore_ctrl_c(tmp_path):
    """Ctrl-C reaches the whole process group: the extractor answers it, its workers do not print tracebacks."""
    seen = []

    def look(n):
        for pid in children(os.getpid()):
            mask = int(next(ln for ln in Path(f"/proc/{pid}/status").read_text().splitlines()
                            if ln.startswith("SigIgn:")).split()[1], 16)
            seen.append(bool(mask & (1 << (signal.SIGINT - 1))))

    extract(Walker(), workers=2, progress=False, chunk_size=4, on_shard=look, shard_dir=tmp_path / "s")
    assert seen and all(seen)


def test_an_output_locked_by_a_live_run_is_refused_in_one_line(tmp_path, capsys):
    from planner.cli import main

    out = tmp_path / "m.npz"
    with file_lock(tmp_path / "m.npz.lock", "output"):
        assert main(["extract", "tests.helpers.toy_system:Walker", "-o", str(out), "--no-progress", "--workers", "1"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("stmplan: error: ") and "in use" in err and str(os.getpid()) in err
    assert not out.exists()
    assert main(["extract", "tests.helpers.toy_system:Walker", "-o", str(out), "--no-progress", "--workers", "1"]) == 0
    assert out.exists() and not (tmp_path / "m.npz.lock").exists()


def test_a_shard_folder_in_use_is_refused(tmp_path):
    shards = tmp_path / "s"
    shards.mkdir()
    with file_lock(shards / LOCK_NAME, "shard folder"), pytest.raises(ModelError, match="in use"):
        extract(Walker(), executor=ThreadPoolExecutor(1), progress=False, shard_dir=shards)
    assert list(shards.iterdir()) == []


# ------------------------------------------------------------------ damaged and foreign shards
def test_damaged_shards_are_detected_and_sampled_again(tmp_path):
    reference = _reference()
    shards = tmp_path / "s"
    _partial(shards, stop=6)
    files = sorted(shards.glob("shard-*.json"))
    assert len(files) == 6
    text = files[0].read_text()
    files[0].write_text(text[: len(text) // 2])                    # truncated
    files[1].write_text("{not json")                               # invalid JSON
    data = json.loads(files[2].read_text())
    data["n"] += 1                                                 # wrong count
    files[2].write_text(json.dumps(data))
    data = json.loads(files[3].read_text())
    data["results"][0]["next"] = 0                                 # a changed sample: checksum mismatch
    files[3].write_text(json.dumps(data))
    data = json.loads(files[4].read_text())
    data["results"][0]["job"] = [10**9, 0, 0]                      # an impossible job, checksum recomputed
    from models.extract.shards import results_digest as _results_digest

    data["digest"] = _results_digest(data["results"])
    files[4].write_text(json.dumps(data))
    with ThreadPoolExecutor(2) as pool, pytest.warns(UserWarning, match="damaged shard"):
        resumed = extract(Walker(), samples=2, seed=3, executor=pool, workers=2, progress=False, shard_dir=shards,
                          resume=True, chunk_size=4)
    _same(reference, resumed)
    damaged = resumed.meta["run"]["damaged_shards"]
    assert len(damaged) == 5 and all(f.name in " ".join(damaged) for f in files[:5])
    assert resumed.meta["run"]["resumed_samples"] == 4  # only the sound shard was taken over
    assert all(f.exists() for f in files[:5])  # not ours any more: never deleted


def test_a_foreign_shard_folder_is_refused_and_never_mixed(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    _partial(a, seed=1)
    before = sorted(p.name for p in a.iterdir())
    for kwargs, what in ((dict(seed=2), "seed"), (dict(samples=1), "samples"), (dict(size=6), "grid")):
        with pytest.raises(ModelError, match=f"another run .*{what}"):
            extract(Walker(size=kwargs.get("size", 5)), samples=kwargs.get("samples", 2), seed=kwargs.get("seed", 1),
                    executor=ThreadPoolExecutor(1), progress=False, shard_dir=a, resume=True)
    assert sorted(p.name for p in a.iterdir()) == before
    # one shard of another run slipped into a folder: refused, naming the file
    _partial(b, seed=2)
    stray = b / "shard-000900.json"
    stray.write_text(sorted(a.glob("shard-*.json"))[0].read_text())
    with pytest.raises(ModelError, match="shard-000900.json.*another run"):
        extract(Walker(), samples=2, seed=2, executor=ThreadPoolExecutor(1), progress=False, shard_dir=b, resume=True)
    assert stray.exists()
    # shard files without a manifest: refused
    c = tmp_path / "c"
    c.mkdir()
    (c / "shard-000000.json").write_text("{}")
    with pytest.raises(ModelError, match="no stmplan-shards.json"):
        extract(Walker(), executor=ThreadPoolExecutor(1), progress=False, shard_dir=c)


# ------------------------------------------------------------------ only our own files are deleted
def test_resume_into_a_users_folder_keeps_the_folder_and_its_files(tmp_path, capsys):
    """A found fault: ``--shard-dir DIR --resume`` deleted DIR and everything in it."""
    from planner.cli import main

    home = tmp_path / "home"
    (home / "project").mkdir(parents=True)
    (home / "notes.txt").write_text("mine")
    (home / "project" / "data.csv").write_text("1,2")
    (home / "shard-notes.json").write_text("{}")  # looks like a shard by name, is not one by content
    out = tmp_path / "m.npz"
    assert main(["extract", "tests.helpers.toy_system:Walker", "-o", str(out), "--shard-dir", str(home), "--resume",
                 "--samples", "2", "--no-progress", "--workers", "1"]) == 0
    assert sorted(p.name for p in home.iterdir()) == ["notes.txt", "project", "shard-notes.json"]
    assert (home / "notes.txt").read_text() == "mine" and (home / "project" / "data.csv").exists()
    _same(_reference(seed=0), load_model(out))
    capsys.readouterr()
    # a folder the user made (empty) stays; the default folder, which the extractor made, goes
    mine = tmp_path / "empty"
    mine.mkdir()
    assert main(["extract", "tests.helpers.toy_system:Walker", "-o", str(out), "--shard-dir", str(mine), "--no-progress",
                 "--workers", "1"]) == 0
    assert mine.is_dir() and list(mine.iterdir()) == []
    assert main(["extract", "tests.helpers.toy_system:Walker", "-o", str(out), "--no-progress", "--workers", "1"]) == 0
    assert not (tmp_path / "m.npz.shards").exists()
    # an interrupted run's default folder is kept for --resume, then goes once the run completes
    _partial(tmp_path / "m.npz.shards", seed=0)
    (tmp_path / "m.npz.shards" / "README").write_text("user's")
    assert main(["extract", "tests.helpers.toy_system:Walker", "-o", str(out), "--no-progress", "--workers", "1", "--samples", "2",
                 "--resume"]) == 0
    assert [p.name for p in (tmp_path / "m.npz.shards").iterdir()] == ["README"]
    assert "README" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "home", "m.npz", "m.npz.shards"]


def test_a_refused_run_leaves_no_folder_behind(tmp_path):
    shards = tmp_path / "new"
    with pytest.raises(ModelError, match="samples"):
        extract(Walker(), samples=0, shard_dir=shards, progress=False)
    assert not shards.exists()
    assert (tmp_path / "s").mkdir() is None
    _partial(tmp_path / "s")
    assert (tmp_path / "s" / MANIFEST_NAME).exists()
    with pytest.raises(ModelError, match="--resume"):
        extract(Walker(), samples=2, seed=3, executor=ThreadPoolExecutor(1), progress=False, shard_dir=tmp_path / "s")


# ------------------------------------------------------------------ Dask
def test_a_dask_worker_killed_mid_run_still_gives_the_identical_model(tmp_path):
    reference = _reference()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        pids = client.run(os.getpid)
        victim = sorted(pids.values())[0]
        killed = []

        def kill_one(n):
            if n == 3 and not killed:
                os.kill(victim, signal.SIGKILL)
                killed.append(victim)

        model = extract(Walker(delay=0.005), samples=2, seed=3, executor=client.get_executor(), workers=2,
                        progress=False, chunk_size=4, on_shard=kill_one, shard_dir=tmp_path / "s")
        assert killed
        wait_for(lambda: not alive(victim), 10, "the killed Dask worker to be gone")
    _same(reference, model)


def test_a_killed_dask_cluster_is_one_line_and_the_extractor_leaves_no_process(tmp_path):
    """``--dask-workers``: the cluster's host process killed (the OOM killer) ends the run in one line, not with
    Dask's CancelledError as an internal error; the extractor killed takes the host and its workers with it."""
    from tests.helpers.processes import ProcessTree

    reference = _reference(size=6)
    args = [SPEC, "-o", "m.npz", "--size", "6", "--samples", "2", "--seed", "3", "--dask-workers", "2", "--chunk-size",
            "4", "--delay", "0.02", "--no-progress"]
    shards = tmp_path / "m.npz.shards"
    for victim in ("host", "extractor"):
        before = len(list(shards.glob("shard-*.json")))
        proc = _cli(*args, *(["--resume"] if victim == "extractor" else []), cwd=tmp_path)
        tree = ProcessTree(proc.pid)
        try:
            wait_for(lambda n=before: len(list(shards.glob("shard-*.json"))) >= n + 3, 60, "three new shards")
            tree.look()
            host = next(p for p, cmd in tree.seen.items() if "models.extract.dask_host" in cmd)
            os.kill(host if victim == "host" else proc.pid, signal.SIGKILL)
            _, err = proc.communicate(timeout=60)
        finally:
            tree.stop()
            if proc.poll() is None:
                proc.kill()
        if victim == "host":
            assert proc.returncode == 1 and err.count("\n") == 1, err
            assert err.startswith("stmplan: error: the process of the local Dask cluster died (exit code -9)")
        wait_for(lambda t=tree: not t.alive_now(), 10, f"the processes of the run {tree.seen} to exit")
    resumed = _cli(*args[:-3], "--no-progress", "--resume", cwd=tmp_path)
    _, err = resumed.communicate(timeout=120)
    assert resumed.returncode == 0, err
    _same(reference, load_model(tmp_path / "m.npz"))


def test_the_schedulers_tasks_go_when_the_client_is_killed(tmp_path):
    reference = _reference(size=6)
    out = tmp_path / "m.npz"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None,
                                  protocol="tcp://", scheduler_port=0) as cl:
        scheduler = cl.scheduler
        args = ["tests.helpers.toy_system:Walker", "-o", str(out), "--size", "6", "--samples", "2", "--seed", "3", "--scheduler",
                cl.scheduler_address, "--chunk-size", "2", "--delay", "0.02", "--no-progress"]
        env = {**os.environ, "PYTHONPATH": str(REPO)}

        def cli(*extra):
            return subprocess.Popen([sys.executable, "-m", "planner.cli", "extract", *args, *extra], cwd=tmp_path,
                                    env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

        client = cli()
        try:
            wait_for(lambda: len(list((tmp_path / "m.npz.shards").glob("shard-*.json"))) >= 3, 60, "three shards")
            assert len(scheduler.tasks) > 0
            os.kill(client.pid, signal.SIGKILL)
            client.wait(timeout=10)
        finally:
            if client.poll() is None:
                client.kill()
        wait_for(lambda: len(scheduler.tasks) == 0, 10, "the scheduler to drop the dead client's tasks")
        resumed = cli("--resume", "--delay", "0")
        _, err = resumed.communicate(timeout=120)
        assert resumed.returncode == 0, err
    _same(reference, load_model(out))


def test_the_cli_reports_a_damaged_shard_in_one_line_and_keeps_it(tmp_path, capsys):
    from planner.cli import main

    shards = tmp_path / "m.npz.shards"
    _partial(shards, seed=0)
    victim = sorted(shards.glob("shard-*.json"))[1]
    victim.write_text(victim.read_text()[:40])
    assert main(["extract", "tests.helpers.toy_system:Walker", "-o", str(tmp_path / "m.npz"), "--samples", "2", "--resume",
                 "--no-progress", "--workers", "1"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert any(line.startswith("stmplan: warning: ") and victim.name in line and "damaged" in line for line in err)
    _same(_reference(seed=0), load_model(tmp_path / "m.npz"))
    assert [p.name for p in shards.iterdir()] == [victim.name]  # not recognisably ours any more: kept
