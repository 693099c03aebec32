"""The SCARA peg-in-hole task (paper section IV): configuration, kinematics, Drake plant, extraction.

* :mod:`models.scara.config` -- :class:`ScaraConfig` (frozen; TOML/YAML files), :func:`wall_rectangles`;
* :mod:`models.scara.kinematics` -- closed-form ``forward``, ``inverse``, ``jacobian``, ``mass_matrix``,
  ``damping_matrix`` (numpy);
* :mod:`models.scara.grid` -- :func:`scara_grid` (the 9 coordinates of Eq. 7), :func:`discretise`;
* :mod:`models.scara.plant` -- :class:`~models.scara.plant.ScaraSimulator` (the Drake diagram, one step);
* :mod:`models.scara.system` -- :class:`~models.scara.system.ScaraSystem`, the task as a :class:`models.system.System`;
* :mod:`models.scara.extract` -- :func:`~models.scara.extract.extract_model` (sampling -> TransitionModel through the
  generic :func:`models.extract.extract`).

Importing this package never imports pydrake: configuration, kinematics and grid are
numpy only; :mod:`models.scara.plant` imports Drake, and :mod:`models.scara.extract` imports
it only inside its worker function.

Example
-------
>>> from models.scara import ScaraConfig, scara_grid
>>> scara_grid(ScaraConfig()).names
('x', 'y', 'alpha', 'xdot', 'ydot', 'alphadot', 'fx', 'fy', 'nz')
"""

from models.scara.config import (
    CONTROL_NAMES,
    ArmConfig,
    ControlConfig,
    GridConfig,
    Rectangle,
    ScaraConfig,
    SimConfig,
    WallConfig,
    config_from_dict,
    config_to_dict,
    control_deltas,
    load_config,
    save_config,
    wall_rectangles,
)
from models.scara.grid import COORDINATES, discretise, scara_grid
from models.scara.system import ScaraSystem

__all__ = [
    "COORDINATES",
    "CONTROL_NAMES",
    "ArmConfig",
    "ControlConfig",
    "GridConfig",
    "Rectangle",
    "ScaraConfig",
    "ScaraSystem",
    "SimConfig",
    "WallConfig",
    "config_from_dict",
    "config_to_dict",
    "control_deltas",
    "discretise",
    "load_config",
    "save_config",
    "scara_grid",
    "wall_rectangles",
]
