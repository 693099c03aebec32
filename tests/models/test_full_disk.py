"""Writes past a file-size limit (a full disk, ``RLIMIT_FSIZE``): the error names the file, no temporary stays.

Found by the fault campaign (``benchmarks/bench_faults.py``, full disk): ``stmplan extract`` and ``stmplan
export`` said only ``[Errno 27] File too large`` (a failed ``write`` names no file), and the exports left their
``.model.tra.tmp`` behind. Python ignores SIGXFSZ, so a write past the limit raises ``OSError(EFBIG)``; the
limit is lowered in this process for the duration of each write.
"""

from __future__ import annotations

import contextlib
import errno
import resource

import pytest

from models._atomic import atomic_text_file, atomic_write_bytes
from models.export import export
from models.extract import file_lock
from models.maze import paper_maze


@contextlib.contextmanager
def _file_size_limit(n_bytes: int):
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (n_bytes, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


def _too_large(err: pytest.ExceptionInfo, path) -> None:
    assert err.value.errno == errno.EFBIG
    assert str(err.value) == f"[Errno {errno.EFBIG}] File too large: {str(path)!r}"


def test_an_atomic_write_past_the_limit_names_its_file_and_leaves_nothing(tmp_path):
    target = tmp_path / "m.npz"
    with _file_size_limit(1000), pytest.raises(OSError) as err:
        atomic_write_bytes(target, bytes(10_000))
    _too_large(err, target)
    with _file_size_limit(1000), pytest.raises(OSError) as err, atomic_text_file(tmp_path / "t.txt") as fh:
        fh.write("x" * 10_000)
    _too_large(err, tmp_path / "t.txt")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fmt", ["prism", "storm", "drn"])
def test_an_export_past_the_limit_names_its_file_and_leaves_no_temporary(tmp_path, fmt):
    out = tmp_path / "out"
    with _file_size_limit(600), pytest.raises(OSError) as err:
        export(paper_maze(), out, fmt=fmt)
    assert err.value.errno == errno.EFBIG and str(out) in str(err.value)
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]
    for p in out.iterdir():  # what is there is complete: the files written before the one that failed
        assert p.stat().st_size < 600


def test_a_lock_that_cannot_be_written_names_its_file_and_is_released(tmp_path):
    lock = tmp_path / "m.npz.lock"
    with _file_size_limit(0), pytest.raises(OSError) as err, file_lock(lock, "output 'm.npz'"):
        pass
    _too_large(err, lock)
    assert not lock.exists()
    with file_lock(lock, "output 'm.npz'"):  # not held by anyone
        assert lock.read_text().strip().isdigit()


def test_the_learning_figure_past_the_limit_leaves_no_partial_png(tmp_path):
    """``stmplan reproduce`` wrote fig3 with ``savefig(path)``, and results.json, report.md and reduction_k1.txt with
    ``write_text``: a full disk left them half-written. They go through models._atomic now."""
    from types import SimpleNamespace

    from planner.figures_learning import plot_fig3

    result = SimpleNamespace(episodes_full=[40.0, 90.0, 300.0], episodes_reduced=[2.0, 3.0, 5.0],
                             settings={"learner": "q", "epsilon": 0.1, "criterion": "policy"},
                             ratio={"min": 18.0, "median": 30.0, "mean": 40.0, "max": 60.0})
    target = tmp_path / "fig3.png"
    with _file_size_limit(2000), pytest.raises(OSError) as err:
        plot_fig3(result, target)
    _too_large(err, target)
    assert list(tmp_path.iterdir()) == []
    assert plot_fig3(result, target).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_reproduce_pipeline_writes_only_through_the_atomic_writers():
    from tests.helpers import ROOT

    for path in sorted((ROOT / "planner" / "paper").glob("*.py")):
        text = path.read_text(encoding="utf-8")
        assert ".write_text(" not in text and ".savefig(" not in text, path.name
