"""The reproduce model cache: its key covers every source file under models/, so an edit re-extracts."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

import models
import models.scara.extract as scara_extract
from models.maze import paper_maze
from models.scara.config import ScaraConfig, config_to_dict
from planner import cache

MODELS = Path(models.__file__).resolve().parent


def test_source_files_cover_the_model_code_and_data():
    rel = {p.relative_to(MODELS).as_posix() for p in cache.source_files()}
    for name in ("grid.py", "transition.py", "extract.py", "io.py", "system.py", "scara/extract.py",
                 "scara/plant.py", "scara/walls.py", "scara/config.py", "scara/default.toml"):
        assert name in rel
    assert not any("__pycache__" in r for r in rel)
    # every .py under models/ is in the list (a new module is covered without editing the list)
    assert {p.relative_to(MODELS).as_posix() for p in MODELS.rglob("*.py") if "__pycache__" not in p.parts} <= rel


@pytest.fixture
def models_copy(tmp_path, monkeypatch) -> Path:
    root = tmp_path / "models"
    shutil.copytree(MODELS, root, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(cache, "_models_root", lambda: root)
    return root


@pytest.mark.parametrize("edited", ["grid.py", "transition.py", "scara/walls.py", "scara/default.toml"])
def test_editing_a_model_source_changes_the_key(models_copy, edited):
    cfg = ScaraConfig()
    before = cache.cache_key(cfg, 1, 0)
    assert cache.cache_key(cfg, 1, 0) == before  # deterministic
    path = models_copy / edited
    path.write_bytes(path.read_bytes() + b"\n# an edit\n")
    assert cache.cache_key(cfg, 1, 0) != before


def test_renaming_a_file_changes_the_digest(models_copy):
    before = cache.source_digest()
    (models_copy / "maze.py").rename(models_copy / "maze2.py")
    assert cache.source_digest() != before


def test_an_edit_re_extracts(models_copy, tmp_path, monkeypatch):
    """cached_extract reuses the file while the sources are unchanged and extracts again after an edit."""
    calls = []

    def fake_extract(config, *, samples, seed, workers, progress):
        calls.append((samples, seed))
        return paper_maze().with_meta({"config": config_to_dict(config), "samples": samples, "seed": seed})

    monkeypatch.setattr(scara_extract, "extract_model", fake_extract)
    store = tmp_path / "cache"
    _, p1, hit1 = cache.cached_extract(samples=1, seed=0, cache_dir=store)
    _, p2, hit2 = cache.cached_extract(samples=1, seed=0, cache_dir=store)
    assert (hit1, hit2) == (False, True) and p1 == p2 and len(calls) == 1
    grid = models_copy / "grid.py"
    grid.write_text(grid.read_text() + "\n# an edit\n")
    _, p3, hit3 = cache.cached_extract(samples=1, seed=0, cache_dir=store)
    assert not hit3 and p3 != p1 and len(calls) == 2
