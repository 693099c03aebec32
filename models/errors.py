"""The exceptions of stmplan, under one root.

Every error the library raises on bad input or bad options derives from :class:`StmplanError`
(a ``ValueError``), so a caller (the CLI among them) catches one class::

    StmplanError(ValueError)
    ├── ModelError            a transition model, its arrays or its file are invalid
    │   ├── ModelFileError    a model file is missing, corrupt, truncated or of an unknown version
    │   └── GridError         a value or index outside a state grid, an unknown coordinate
    ├── ExtractionInterrupted an extraction stopped on request (its shards are kept for --resume)
    ├── ExtractionFailed      an extraction cannot go on (its workers keep dying; its shards are kept)
    ├── LearningError         bad options or input of a learner or a learning study
    ├── DependencyNotInstalled an optional dependency (an extra: pandas, pyarrow) is missing
    └── (in their packages)   ReductionError, PlanningError, RefineError, and the system packages'
                              errors (ConfigError, SimulationError, ...)
"""

from __future__ import annotations

__all__ = ["StmplanError", "ModelError", "ModelFileError", "GridError", "ExtractionInterrupted", "ExtractionFailed",
           "LearningError", "DependencyNotInstalled"]


class StmplanError(ValueError):
    """The root of every error stmplan raises on bad input, bad options or an impossible request."""


class ModelError(StmplanError):
    """A transition model, its arrays or its file are invalid."""


class ModelFileError(ModelError):
    """A model file is missing, corrupt, truncated or of an unknown format version."""


class GridError(ModelError):
    """A value or index lies outside a state grid, or a coordinate is unknown."""


class ExtractionInterrupted(StmplanError):
    """An extraction was stopped on request (a callback, a signal); the shards written so far are kept."""


class ExtractionFailed(StmplanError):
    """An extraction cannot go on: its worker processes keep dying (killed, out of memory, a crashing simulator).

    The shards written so far are kept: ``--resume`` goes on from them.
    """


class LearningError(StmplanError):
    """Bad options or input of a learner, a learning environment or a learning study."""


class DependencyNotInstalled(StmplanError):
    """An optional dependency (an extra of the package: pandas, pyarrow, stormpy, ...) is not installed."""
