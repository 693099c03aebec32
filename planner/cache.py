"""The extracted-model cache of ``stmplan reproduce``: a file per provenance, re-extracted when any of it changes.

A cached model is named by :func:`cache_key`, a hash of everything the extracted model
depends on: the configuration, K, the seed, the package versions and the digest of every
source file under ``models/`` (the model type, the grid, the generic extractor, the
system packages and their data files such as ``default.toml``). Editing any of them
gives a new key, so the next run extracts again instead of reusing a stale model.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

__all__ = ["cache_key", "cached_extract", "default_cache_dir", "source_files", "source_digest", "package_versions"]

#: Files of ``models/`` that can shape an extracted model (code and the data files it reads).
_SOURCE_SUFFIXES = (".py", ".toml")


def default_cache_dir() -> Path:
    """``$STMPLAN_CACHE``, else ``$XDG_CACHE_HOME/stmplan``, else ``~/.cache/stmplan``."""
    if os.environ.get("STMPLAN_CACHE"):
        return Path(os.environ["STMPLAN_CACHE"])
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "stmplan"


def _models_root() -> Path:
    import models

    return Path(models.__file__).resolve().parent


def source_files(root: Path | None = None) -> list[Path]:
    """Every ``.py`` and ``.toml`` file under ``models/`` (recursively), sorted by path relative to ``root``."""
    root = _models_root() if root is None else Path(root)
    files = [p for p in root.rglob("*") if p.suffix in _SOURCE_SUFFIXES and p.is_file()
             and "__pycache__" not in p.relative_to(root).parts]
    return sorted(files, key=lambda p: p.relative_to(root).as_posix())


def source_digest(root: Path | None = None) -> str:
    """SHA-256 (16 hex digits) over the relative path and bytes of every file of :func:`source_files`."""
    root = _models_root() if root is None else Path(root)
    h = hashlib.sha256()
    for p in source_files(root):
        rel = p.relative_to(root).as_posix().encode()
        data = p.read_bytes()
        h.update(len(rel).to_bytes(8, "little") + rel + len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()[:16]


def package_versions() -> dict[str, str]:
    """Installed versions of stmplan and of the packages that shape a model (``"unknown"`` if absent)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for pkg in ("stmplan", "drake", "numpy", "scipy"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "unknown"
    return out


def cache_key(config, samples: int, seed: int) -> str:
    """Hash of everything an extracted model depends on: configuration, K, seed, versions, sources."""
    from models.scara.config import config_to_dict

    blob = json.dumps({"config": config_to_dict(config), "samples": int(samples), "seed": int(seed),
                       "versions": package_versions(), "sources": source_digest()}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def cached_extract(config=None, *, samples: int = 1, seed: int = 0, cache_dir: Path | None = None,
                   workers: int | None = None, progress: bool = False):
    """The SCARA model for ``(config, samples, seed)``: from the cache when its provenance matches, else extracted.

    Returns
    -------
    (TransitionModel, Path of the cached file, bool hit)
    """
    from models.io import load_model
    from models.scara.config import ScaraConfig, config_to_dict
    from models.scara.extract import extract_model

    config = ScaraConfig() if config is None else config
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = cache / f"scara-K{samples}-seed{seed}-{cache_key(config, samples, seed)}.npz"
    if path.exists():
        try:
            model = load_model(path)
            meta = model.meta
            if (meta.get("config") == json.loads(json.dumps(config_to_dict(config))) and meta.get("samples") == samples
                    and meta.get("seed") == seed):
                return model, path, True
        except (OSError, ValueError):
            pass  # a damaged or foreign file: extract again and overwrite it
    model = extract_model(config, samples=samples, seed=seed, workers=workers, progress=progress)
    cache.mkdir(parents=True, exist_ok=True)
    model.save(path)
    return model, path, False
