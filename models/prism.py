"""PRISM models in: a PRISM MDP or DTMC, built by Storm, as a :class:`~models.transition.TransitionModel`.

The translation (stormpy is imported only inside the functions; it is the optional extra
``stmplan[storm]``):

* coordinates -- the PRISM variables (global ones first, then each module's integers and booleans
  in declaration order) with their declared ranges; booleans range over ``0, 1``;
* states -- the reachable valuations, in Storm's state order;
* controls -- the choice labels (the action of the command, ``a+b`` if a choice carries several);
  an unlabelled choice is named by its module and command (``module.k``, ``k`` counting the module's
  commands from 0), one without a command (Storm's deadlock self-loop) by its position (``choiceK``);
  a name repeated within one state gets ``#2``, ``#3`` ... Actions absent from a state are disabled there
  (``TransitionModel.enabled``); a DTMC has the single action ``step``;
* cost -- the chosen reward model: state reward plus state-action reward (plus the expected
  transition reward) of each choice; it must be non-negative;
* terminal -- the states of the goal label, absorbing and cost-free for every action;
* ``meta["initial"]`` -- Storm's initial state (a list if there are several).

The optimal cost-to-go of the result is then Storm's ``Rmin=? [F "goal"]`` with that reward model.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from models.errors import ModelError
from models.grid import Coordinate, StateGrid
from models.transition import TransitionModel

__all__ = ["load_prism", "build_storm_model", "from_storm", "rmin_formula", "STORMPY_HINT"]

#: How to install the optional dependency, for error messages.
STORMPY_HINT = "reading PRISM models needs stormpy: pip install 'stmplan[storm]' (or pip install stormpy)"


def _stormpy():
    try:
        import stormpy
    except ImportError:
        raise ModelError(STORMPY_HINT) from None
    return stormpy


@contextlib.contextmanager
def _storm_errors(what: str):
    """Keep Storm's own log (it writes ``ERROR (...)`` lines to stdout) quiet; its exceptions become ModelErrors."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = []
    with tempfile.TemporaryFile() as sink:
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
                os.dup2(sink.fileno(), fd)
            except OSError:  # no such stream to silence
                pass
        try:
            yield
        except ModelError:
            raise
        except Exception as exc:  # noqa: BLE001 - stormpy raises RuntimeError/StormError with the reason
            msg = " ".join(str(exc).split()) or type(exc).__name__
            msg = re.sub(r"^[A-Za-z]+Exception: ", "", msg)
            raise ModelError(f"{what}: {msg}") from None
        finally:
            for fd, dup in saved:
                os.dup2(dup, fd)
                os.close(dup)


def _parse_constants(constants) -> str:
    if constants is None:
        return ""
    if isinstance(constants, str):
        return constants.strip()
    if isinstance(constants, Mapping):
        return ",".join(f"{k}={v}" for k, v in constants.items())
    raise ModelError(f"constants must be a string 'N=V,...' or a mapping, got {type(constants).__name__}")


def build_storm_model(path, *, constants=None):
    """Parse a PRISM file and build it with Storm (state valuations, choice labels and origins, all rewards).

    Parameters
    ----------
    path : path-like
        The PRISM file (``.nm``/``.pm``/``.prism``).
    constants : str or mapping, optional
        Values of undefined constants, ``"N=3,p=0.5"`` or ``{"N": 3}``.

    Returns
    -------
    (program, model)
        The constant-substituted ``stormpy.PrismProgram`` and the built sparse model.

    Raises
    ------
    ModelError
        stormpy missing, an unreadable or invalid file, undefined or unknown constants,
        a model type other than MDP or DTMC.
    """
    stormpy = _stormpy()
    path = Path(path)
    where = f"PRISM file {str(path)!r}"
    if not path.is_file():
        raise ModelError(f"{where} does not exist")
    with _storm_errors(f"{where} cannot be parsed"):
        program = stormpy.parse_prism_program(str(path), prism_compatibility=True)  # read files as PRISM does
    kind = program.model_type.name
    if kind not in ("MDP", "DTMC"):
        raise ModelError(f"{where} is a {kind}; stmplan imports only MDPs and DTMCs")
    const = _parse_constants(constants)
    if const:
        with _storm_errors(f"{where}: bad --const {const!r}"):
            program, _ = stormpy.instantiate_constants(program, const)
    if program.has_undefined_constants:
        names = [c.name for c in program.get_undefined_constants()]
        raise ModelError(f"{where} has undefined constants {names}; give them with --const "
                         + ",".join(f"{n}=..." for n in names))
    with _storm_errors(f"{where} cannot be built"):
        program = program.substitute_constants()
        opts = stormpy.BuilderOptions([])
        opts.set_build_state_valuations(True)
        opts.set_build_choice_labels(True)
        opts.set_build_choice_origins(True)
        opts.set_build_all_reward_models(True)
        opts.set_build_all_labels(True)
        model = stormpy.build_model(program, options=opts)
    return program, model


def _variables(program) -> list[tuple[str, object, int, int]]:
    """``(name, expression variable, lower, upper)`` of every PRISM variable, globals first."""
    out = []

    def add(ints, bools):
        for v in ints:
            out.append((v.name, v.expression_variable, v.lower_bound_expression.evaluate_as_int(),
                        v.upper_bound_expression.evaluate_as_int()))
        for v in bools:
            out.append((v.name, v.expression_variable, 0, 1))

    add(program.global_integer_variables, program.global_boolean_variables)
    for mod in program.modules:
        add(mod.integer_variables, mod.boolean_variables)
    return out


def _command_names(program) -> dict[int, str]:
    names = {}
    for mod in program.modules:
        for k, cmd in enumerate(mod.commands):
            names[int(cmd.global_index)] = f"{mod.name}.{k}"
    return names


def _check_goal_and_reward(model, goal: str, reward: str | None) -> str:
    """The reward model's name (the only one when ``reward`` is None); ModelError for unknown names."""
    labels = sorted(str(x) for x in model.labeling.get_labels())
    if not model.labeling.contains_label(goal):
        raise ModelError(f"goal label {goal!r} is not in the model; its labels are {labels}")
    rewards = sorted(model.reward_models.keys())
    if reward is None:
        if len(rewards) != 1:
            raise ModelError(f"the model has {len(rewards)} reward models {rewards}; choose one with --reward"
                             if rewards else "the model has no reward model to use as the cost")
        reward = rewards[0]
    if reward not in model.reward_models:
        raise ModelError(f"reward model {reward!r} is not in the model; its reward models are {rewards}")
    return reward


def _grid_and_cells(program, model, variables) -> tuple[StateGrid, np.ndarray]:
    """The PRISM variables as a grid, and each state's valuation as its cell."""
    n = int(model.nr_states)
    sv = model.state_valuations
    coords, index = [], np.empty((n, len(variables)), dtype=np.int64)
    for k, (name, var, lo, hi) in enumerate(variables):
        if var.has_boolean_type():
            vals = np.asarray(sv.get_boolean_values(var), dtype=np.int64)
        else:
            vals = np.asarray(sv.get_int64_values(var), dtype=np.int64)
        if vals.size and (vals.min() < lo or vals.max() > hi):
            raise ModelError(f"variable {name!r} takes values outside its range {lo}..{hi}")
        coords.append(Coordinate(name, tuple(float(v) for v in range(lo, hi + 1))))
        index[:, k] = vals - lo
    span = float(np.prod([float(c.size) for c in coords]))
    if span >= 2.0**62:
        raise ModelError(f"the variables' ranges span {span:.3g} cells, too many")
    grid = StateGrid(tuple(coords))
    return grid, grid.ravel(index)


def _action_names(program, model, starts: np.ndarray) -> tuple[list[str], np.ndarray]:
    """Control names and the control of every Storm choice (row), see the module docstring."""
    n, n_rows = starts.size - 1, int(starts[-1])
    if model.model_type.name == "DTMC":
        return ["step"], np.zeros(n_rows, dtype=np.int64)
    cl = model.choice_labeling if model.has_choice_labeling() else None
    co = model.choice_origins if model.has_choice_origins() else None
    cmd = _command_names(program) if co is not None else {}
    names, ids = [], {}
    action_of_row = np.empty(n_rows, dtype=np.int64)
    for i in range(n):
        seen: dict[str, int] = {}
        for pos, r in enumerate(range(starts[i], starts[i + 1])):
            lab = sorted(cl.get_labels_of_choice(r)) if cl is not None else []
            if lab:
                name = "+".join(lab)
            else:
                origin = sorted(cmd[int(c)] for c in co.get_command_set(r)) if co is not None else []
                name = "+".join(origin) if origin else f"choice{pos}"
            seen[name] = seen.get(name, 0) + 1
            if seen[name] > 1:
                name = f"{name}#{seen[name]}"
            if name not in ids:
                ids[name] = len(names)
                names.append(name)
            action_of_row[r] = ids[name]
    return names, action_of_row


def _entries(matrix) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(row, column, value)`` of every entry of a Storm sparse matrix."""
    rows, cols, vals = [], [], []
    for r in range(int(matrix.nr_rows)):
        for e in matrix.get_row(r):
            rows.append(r)
            cols.append(e.column)
            vals.append(e.value)
    return (np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64), np.asarray(vals, dtype=np.float64))


def _choice_cost(model, reward: str, state_of_row: np.ndarray, P_rows: sp.csr_matrix) -> np.ndarray:
    """Expected reward of every choice: state reward + state-action reward + expected transition reward."""
    rm = model.reward_models[reward]
    c_row = np.zeros(P_rows.shape[0])
    if rm.has_state_rewards:
        c_row += np.asarray(rm.state_rewards, dtype=np.float64)[state_of_row]
    if rm.has_state_action_rewards:
        c_row += np.asarray(rm.state_action_rewards, dtype=np.float64)
    if rm.has_transition_rewards:  # sum_j p_ij r_ij
        r, c, v = _entries(rm.transition_rewards)
        R = sp.csr_matrix((v, (r, c)), shape=P_rows.shape)
        c_row += np.asarray(P_rows.multiply(R).sum(axis=1)).ravel()
    if np.any(c_row < 0):
        r = int(np.flatnonzero(c_row < 0)[0])
        raise ModelError(f"reward model {reward!r} gives a negative reward {float(c_row[r])!r} in state "
                         f"{int(state_of_row[r])}; costs must be non-negative")
    return c_row


def from_storm(program, model, *, goal: str, reward: str | None = None, source: str | None = None,
               constants: str | None = None) -> TransitionModel:
    """Translate a Storm model built by :func:`build_storm_model` (see the module docstring).

    Parameters
    ----------
    program, model
        As returned by :func:`build_storm_model`.
    goal : str
        The label whose states are terminal.
    reward : str, optional
        Reward model giving the cost; default: the only one (an error if there are several or none).
    source, constants : str, optional
        Recorded in ``meta`` (file name, constant definitions).

    Raises
    ------
    ModelError
        Unknown goal label or reward model, negative rewards, variables whose grid is too large.
    """
    stormpy = _stormpy()
    kind = model.model_type.name
    if kind not in ("MDP", "DTMC"):
        raise ModelError(f"the model is a {kind}; stmplan imports only MDPs and DTMCs")
    reward = _check_goal_and_reward(model, goal, reward)
    variables = _variables(program)
    if not variables:
        raise ModelError("the model has no variables")
    grid, cells = _grid_and_cells(program, model, variables)
    n, tm = int(model.nr_states), model.transition_matrix
    starts = np.array([tm.get_row_group_start(i) for i in range(n)] + [int(tm.nr_rows)], dtype=np.int64)
    names, action_of_row = _action_names(program, model, starts)
    m = len(names)
    state_of_row = np.repeat(np.arange(n, dtype=np.int64), np.diff(starts))
    rows, cols, probs = _entries(tm)
    c_row = _choice_cost(model, reward, state_of_row, sp.csr_matrix((probs, (rows, cols)), shape=(starts[-1], n)))

    goal_states = np.zeros(n, dtype=bool)
    goal_states[list(model.labeling.get_states(goal))] = True
    enabled = np.zeros((n, m), dtype=bool)
    enabled[state_of_row, action_of_row] = True
    enabled[goal_states] = True  # goal states: every control a cost-free self-loop
    keep = ~goal_states[state_of_row[rows]]
    term = np.flatnonzero(goal_states)
    t_rows = (term[:, None] * m + np.arange(m)).ravel()
    target = state_of_row * m + action_of_row
    P = sp.csr_matrix((np.concatenate([probs[keep], np.ones(t_rows.size)]),
                       (np.concatenate([target[rows[keep]], t_rows]), np.concatenate([cols[keep], np.repeat(term, m)]))),
                      shape=(n * m, n))
    cost = np.zeros((n, m))
    cost[state_of_row, action_of_row] = c_row
    cost[goal_states] = 0.0
    initial = [int(s) for s in model.initial_states]
    meta = {"builder": "models.prism", "source": source, "prism_type": kind.lower(), "goal": goal, "reward": reward,
            "constants": constants or "", "variables": {name: [lo, hi] for name, _, lo, hi in variables},
            "initial": initial[0] if len(initial) == 1 else initial,
            "stormpy": getattr(stormpy, "__version__", "unknown")}
    return TransitionModel(grid, cells, tuple(names), P, cost, goal_states, meta=meta,
                           enabled=None if enabled.all() else enabled)


def rmin_formula(goal: str, reward: str | None) -> str:
    """Storm's formula for the optimal cost-to-go of an imported model, ``R{"reward"}min=? [F "goal"]``.

    An unnamed reward model (``reward`` empty or None) is addressed without a name.
    """
    head = f'R{{"{reward}"}}min' if reward else "Rmin"
    return f'{head}=? [F "{goal}"]'


def load_prism(path, *, goal: str, reward: str | None = None, constants=None) -> TransitionModel:
    """A PRISM MDP or DTMC file as a :class:`TransitionModel` (built by Storm; see the module docstring).

    Parameters
    ----------
    path : path-like
    goal : str
        Label of the terminal (goal) states.
    reward : str, optional
        Reward model giving the cost (default: the only one).
    constants : str or mapping, optional
        Values of undefined constants, ``"N=3,p=0.5"``.

    Raises
    ------
    ModelError
        See :func:`build_storm_model` and :func:`from_storm`.
    """
    program, model = build_storm_model(path, constants=constants)
    return from_storm(program, model, goal=goal, reward=reward, source=Path(path).name,
                      constants=_parse_constants(constants))
