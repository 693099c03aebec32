"""Export a model to model-checker formats, so anyone can cross-check us.

Three writers, all for an MDP with one choice per enabled (state, action) in action
order (a state's choices are numbered ``0..k-1`` over its enabled actions, see
``TransitionModel.enabled``; a terminal state without enabled actions gets one
self-loop choice), the stage cost as a reward structure named ``cost``, every state
labelled ``init`` (unless ``initial`` says otherwise) and terminal states
labelled ``goal``. The optimal cost-to-go is then ``Rmin=? [F "goal"]``.

* :func:`export_prism` -- PRISM's explicit format (``.tra``, ``.lab``,
  ``.trew``, ``.sta``), as read by ``prism -importmodel model.tra,lab,trew,sta``.
* :func:`export_storm` -- Storm's explicit format (``.tra`` with the ``mdp``
  hint, ``.lab`` with ``#DECLARATION``, ``.trans.rew``), as read by
  ``storm --explicit model.tra model.lab --transrew model.trans.rew`` and
  ``stormpy.build_model_from_explicit``. PRISM and Storm differ in the headers
  of these files, so one set cannot serve both.
* :func:`export_drn` -- Storm's DRN format (one self-describing file with
  action names and state-action rewards), read by ``storm --explicit-drn``
  and ``stormpy.build_model_from_drn``.

And for a solved model, :func:`export_policy` (``stmplan export MODEL --policy``): the policy table
(:mod:`models.tables`) or, with :func:`export_policy_drn`, the Markov chain the policy induces (a DTMC in DRN,
the policy's cost as a state reward), so that ``R=? [F "goal"]`` in Storm is the policy's expected cost to the
goal: ``J*`` at every state for the optimal policy.

A discounted model (``TransitionModel.discount``) is refused by the three MDP writers: export its SSP form
``model.as_ssp()`` (one more terminal state, labelled ``goal`` like the others, so
that ``Rmin=? [F "goal"]`` is the discounted cost-to-go), or, for a scalar
discount ``alpha``, the undiscounted model with Storm's ``Rmin=? [Cdiscount=alpha]``. A policy's chain
(:func:`export_policy_drn`) of a discounted model is written in that SSP form by itself.

Probabilities and costs are written with Python's shortest round-trip
``repr``, so the numbers read back are the model's doubles exactly. Explicit
formats carry a cost as a transition reward on every successor of a choice;
the expected value ``sum_j p_ij(u) cost(i, u)`` is then ``cost(i, u)`` up to
rounding in the sum. DRN carries the state-action cost exactly.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from models._atomic import atomic_text_file
from models.errors import ModelError
from models.tables import (
    POLICY_TABLE_FORMATS,
    build_policy_table,
    policy_table_format,
    validated_policy,
    write_policy_table,
)
from models.transition import TransitionModel, discount_text

__all__ = ["export", "export_prism", "export_storm", "export_drn", "to_stormpy", "export_policy", "export_policy_drn",
           "policy_output_format", "EXPORT_FORMATS", "POLICY_FORMATS"]

#: Formats understood by :func:`export` (``stmplan export --format``).
EXPORT_FORMATS = ("prism", "storm", "drn")

#: Formats of :func:`export_policy` (``stmplan export --policy --format``): the table's, and ``drn`` for the chain.
POLICY_FORMATS = (*POLICY_TABLE_FORMATS, "drn")

_CHUNK = 1 << 16


def _initial_mask(model: TransitionModel, initial: int | Sequence[int] | None) -> np.ndarray:
    mask = np.zeros(model.n_states, dtype=bool)
    if initial is None:
        mask[:] = True
        return mask
    idx = np.atleast_1d(np.asarray(initial))
    if idx.size == 0 or idx.ndim != 1 or idx.dtype.kind not in "iu":
        raise ModelError(f"initial must be a state index or a non-empty sequence of them, got {initial!r}")
    bad = (idx < 0) | (idx >= model.n_states)
    if bad.any():
        raise ModelError(f"initial state {int(idx[bad][0])} outside 0..{model.n_states - 1}")
    mask[idx] = True
    return mask


def _choices(model: TransitionModel):
    """``(P, on)``: the model's ``P`` and the exported choices ``on`` (n_states, n_actions).

    ``on`` is the enabled mask, plus action 0 at a terminal state without enabled actions, whose row
    of the returned ``P`` is then a self-loop (model checkers need one choice per state).

    Raises
    ------
    ModelError
        A discounted model: the exports are undiscounted MDPs.
    """
    if model.is_discounted:
        raise ModelError(f"the model-checker exports are undiscounted MDPs, and this model has discount "
                         f"{discount_text(model)}; export model.as_ssp() (its stop state is terminal, "
                         f"so Rmin=? [F \"goal\"] is the discounted J), or the undiscounted model and ask "
                         f"Storm for Rmin=? [Cdiscount=alpha]")
    on = np.asarray(model.enabled)
    if model.all_enabled:
        return model.P, on
    bare = np.flatnonzero(model.terminal & ~on.any(axis=1))
    if bare.size == 0:
        return model.P, on
    on = on.copy()
    on[bare, 0] = True
    loops = sp.csr_matrix((np.ones(bare.size), (bare * model.n_actions, bare)), shape=model.P.shape)
    return (model.P + loops).tocsr(), on


def _local_choice(on: np.ndarray) -> np.ndarray:
    """``(n_states, n_actions)`` index of each action among its state's exported choices (-1 if not one)."""
    return np.where(on, np.cumsum(on, axis=1) - 1, -1)


def _entries(model: TransitionModel, P=None, on=None):
    """``(src, action, choice, dst, prob)`` of every stored transition, in row order; ``choice`` is state-local."""
    if P is None:
        P, on = _choices(model)
    rows = np.repeat(np.arange(P.shape[0], dtype=np.int64), np.diff(P.indptr))
    src, action = np.divmod(rows, model.n_actions)
    choice = action if model.all_enabled else _local_choice(on)[src, action]
    return src, action, choice, P.indices.astype(np.int64), P.data


def _strings(a: np.ndarray) -> list[str]:
    """Text of every element: ints in decimal, floats by shortest round-trip ``repr`` (cached per distinct value)."""
    a = np.asarray(a)
    if a.dtype.kind in "iu":
        return list(map(str, a.tolist()))
    uniq, inv = np.unique(a, return_inverse=True)
    text = np.array([repr(v) for v in uniq.tolist()], dtype=object)
    return text[inv.ravel()].tolist()


def _write_lines(path: Path, head: Iterable[str], columns: Sequence[np.ndarray]) -> None:
    """Write ``head`` lines, then one line per row of ``columns`` joined by spaces."""
    with atomic_text_file(path, encoding="ascii") as fh:
        for line in head:
            fh.write(line + "\n")
        n = len(columns[0]) if columns else 0
        for start in range(0, n, _CHUNK):
            parts = [_strings(c[start:start + _CHUNK]) for c in columns]
            fh.write("".join(" ".join(row) + "\n" for row in zip(*parts)))


def _cost_entries(model: TransitionModel):
    src, action, choice, dst, prob = _entries(model)
    cost = model.cost[src, action]
    keep = cost != 0
    return src[keep], choice[keep], dst[keep], cost[keep]


def export_prism(model: TransitionModel, directory, *, basename: str = "model",
                 initial: int | Sequence[int] | None = None) -> dict[str, Path]:
    """Write PRISM explicit files ``<basename>.tra``, ``.lab``, ``.trew`` and ``.sta`` into ``directory``.

    * ``.tra``: first line ``n_states n_choices n_transitions``, then ``src choice dst prob``;
    * ``.lab``: first line ``0="init" 1="deadlock" 2="goal"``, then ``state: label ...``;
    * ``.trew``: first line ``n_states n_choices n_rewards``, then ``src choice dst cost``;
    * ``.sta``: first line ``(name,...)`` of the coordinates, then ``state:(grid indices)``.

    Returns
    -------
    dict
        ``{"tra": path, "lab": path, "trew": path, "sta": path}``.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    n = model.n_states
    init = _initial_mask(model, initial)
    P, on = _choices(model)
    n_choices = int(on.sum())
    src, _, choice, dst, prob = _entries(model, P, on)
    out = {k: directory / f"{basename}.{k}" for k in ("tra", "lab", "trew", "sta")}
    _write_lines(out["tra"], [f"{n} {n_choices} {src.size}"], [src, choice, dst, prob])
    labels = [f"{i}: " + " ".join(x for x, on in (("0", init[i]), ("2", model.terminal[i])) if on)
              for i in np.flatnonzero(init | model.terminal)]
    _write_lines(out["lab"], ['0="init" 1="deadlock" 2="goal"', *labels], [])
    cs, cc, cd, cv = _cost_entries(model)
    _write_lines(out["trew"], [f"{n} {n_choices} {cs.size}"], [cs, cc, cd, cv])
    states = [f"{i}:(" + ",".join(map(str, row)) + ")" for i, row in enumerate(model.state_index.tolist())]
    _write_lines(out["sta"], ["(" + ",".join(model.coordinate_names) + ")", *states], [])
    return out


def export_storm(model: TransitionModel, directory, *, basename: str = "model",
                 initial: int | Sequence[int] | None = None) -> dict[str, Path]:
    """Write Storm explicit files ``<basename>.tra``, ``.lab`` and ``.trans.rew`` into ``directory``.

    * ``.tra``: first line ``mdp``, then ``src choice dst prob``;
    * ``.lab``: ``#DECLARATION`` / ``init goal`` / ``#END``, then ``state label ...``;
    * ``.trans.rew``: ``src choice dst cost`` (only non-zero costs).

    Returns
    -------
    dict
        ``{"tra": path, "lab": path, "trans.rew": path}``.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    init = _initial_mask(model, initial)
    src, _, choice, dst, prob = _entries(model)
    out = {k: directory / f"{basename}.{k}" for k in ("tra", "lab", "trans.rew")}
    _write_lines(out["tra"], ["mdp"], [src, choice, dst, prob])
    labels = [f"{i} " + " ".join(x for x, on in (("init", init[i]), ("goal", model.terminal[i])) if on)
              for i in np.flatnonzero(init | model.terminal)]
    _write_lines(out["lab"], ["#DECLARATION", "init goal", "#END", *labels], [])
    cs, cc, cd, cv = _cost_entries(model)
    _write_lines(out["trans.rew"], [], [cs, cc, cd, cv])
    return out


def export_drn(model: TransitionModel, path, *, initial: int | Sequence[int] | None = None) -> Path:
    """Write Storm's DRN format to ``path``: an MDP with action names and the reward model ``cost``.

    Returns
    -------
    pathlib.Path
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n, m = model.n_states, model.n_actions
    init = _initial_mask(model, initial)
    P, on = _choices(model)
    r = np.flatnonzero(on.ravel())  # exported rows (state-action pairs), in order
    q = np.arange(r.size, dtype=np.int64)
    # Line numbers in the file body: state i's line, then per choice its line and its entries.
    indptr = P.indptr.astype(np.int64)
    i_of_row = r // m
    before = np.concatenate([[0], np.cumsum(on.sum(axis=1))[:-1]])  # choices of the states before i
    state_line = np.arange(n, dtype=np.int64) + before + indptr[0:n * m:m]
    action_line = i_of_row + 1 + q + indptr[r]
    entry_q = np.repeat(q, np.diff(indptr)[r])  # entries of exported rows are all entries (others are empty)
    entry_line = i_of_row[entry_q] + 2 + entry_q + np.arange(P.nnz, dtype=np.int64)
    body = np.empty(n + r.size + P.nnz, dtype=object)
    labels = np.where(init, " init", "").astype(object) + np.where(model.terminal, " goal", "").astype(object)
    body[state_line] = [f"state {i}{lab}" for i, lab in enumerate(labels.tolist())]
    names = [f"\taction {a} [" for a in model.actions]
    body[action_line] = [names[u] + c + "]" for u, c in zip((r % m).tolist(), _strings(model.cost.ravel()[r]))]
    body[entry_line] = ["\t\t" + j + " : " + p for j, p in zip(_strings(P.indices), _strings(P.data))]
    with atomic_text_file(path, encoding="ascii") as fh:
        fh.write("// Exported by stmplan (models.export.export_drn)\n")
        builder = model.meta.get("builder")
        if isinstance(builder, str) and builder.isascii() and builder.isprintable():
            fh.write(f"// builder: {builder}\n")
        fh.write(f"@type: MDP\n@value_type: double\n@parameters\n\n@reward_models\ncost\n"
                 f"@nr_states\n{n}\n@nr_choices\n{r.size}\n@model\n")
        for start in range(0, body.size, _CHUNK):
            fh.write("\n".join(body[start:start + _CHUNK].tolist()) + "\n")
    return path


def to_stormpy(model: TransitionModel, *, initial: int | Sequence[int] | None = None):
    """The model as an in-memory Storm MDP (``stormpy.models.SparseMdp``), for cross-checks.

    One row group per state, one row per enabled action (see :func:`_choices`); label ``goal`` on the terminal states and ``init`` on
    ``initial`` (default: every state); the expected stage cost as the state-action reward model ``cost``,
    so ``Rmin=? [F "goal"]`` is the optimal cost-to-go. Needs stormpy (the ``test`` extra).
    """
    from stormpy import datastructures as sds
    from stormpy import models as smodels

    init = _initial_mask(model, initial)
    P, on = _choices(model)
    n = model.n_states
    keep = on.ravel()
    P = P[np.flatnonzero(keep)]  # only the enabled choices
    n_rows = P.shape[0]
    rows = np.repeat(np.arange(n_rows), np.diff(P.indptr))
    starts = np.concatenate([[0], np.cumsum(on.sum(axis=1))[:-1]])
    b = sds.SparseMatrixBuilder[float](rows=n_rows, columns=n, entries=P.nnz, force_dimensions=True,
                                       has_custom_row_grouping=True, row_groups=n)
    b.add_next_values(rows.tolist(), P.indices.tolist(), P.data.tolist(), starts.tolist())
    labels = smodels.StateLabeling(n)
    # Python lists: a one-element numpy array would silently mark every state (NOTES.md).
    labels.add_label("goal")
    labels.set_states("goal", sds.BitVector(n, np.flatnonzero(model.terminal).tolist()))
    labels.add_label("init")
    labels.set_states("init", sds.BitVector(n, np.flatnonzero(init).tolist()))
    cost = smodels.SparseRewardModel(optional_state_action_reward_vector=np.asarray(model.cost).ravel()[keep].tolist())
    comp = smodels.SparseModelComponents(transition_matrix=b.build(), state_labeling=labels,
                                         reward_models={"cost": cost})
    return smodels.SparseMdp(comp)


def export(model: TransitionModel, out, *, fmt: str, basename: str = "model") -> list[Path]:
    """Write ``model`` in format ``fmt`` (one of :data:`EXPORT_FORMATS`) into directory ``out``; the paths written."""
    if fmt == "prism":
        return list(export_prism(model, out, basename=basename).values())
    if fmt == "storm":
        return list(export_storm(model, out, basename=basename).values())
    if fmt == "drn":
        return [export_drn(model, Path(out) / f"{basename}.drn")]
    raise ModelError(f"unknown export format {fmt!r}; choose one of {list(EXPORT_FORMATS)}")


def _valuation_comments(model: TransitionModel) -> list[str]:
    """``//[x=0.28 & y=0.31 & ...]`` of every state: its coordinate values, as Storm writes state valuations."""
    index = model.state_index
    text = None
    for k, c in enumerate(model.grid.coordinates):
        part = np.array([f"{c.name}={v!r}" for v in np.asarray(c.values, dtype=float).tolist()], dtype=object)[index[:, k]]
        text = part if text is None else text + " & " + part
    return ("//[" + text + "]").tolist()


def export_policy_drn(model: TransitionModel, policy, path, *, initial: int | Sequence[int] | None = None) -> Path:
    r"""Write the Markov chain that ``policy`` induces on ``model`` as Storm's DRN (a DTMC), atomically.

    One state per model state, in order. State ``i``'s one choice is the policy's control :math:`\mu(i)`, named as
    in the model, with the successors :math:`p_{ij}(\mu(i))`; its stage cost :math:`g(i, \mu(i))` is the state
    reward of the reward model ``cost``. A terminal state, and a state without a control (``policy`` -1 there: no
    proper policy, the solvers' hopeless states), is a cost-free self loop (action ``__NOLABEL__``). Labels:
    ``init`` on every state (or on ``initial``), ``goal`` on the terminal states, ``hopeless`` on the states without
    a control. Each state line is followed by its coordinates as the comment ``//[x=0.28 & y=0.31 & ...]``, the way
    Storm writes state valuations (its parser skips comments). ``R=? [F "goal"]`` is then the policy's expected
    cost to the goal, ``inf`` where the goal is not reached almost surely: for the optimal policy, ``J*``.

    A discounted model's chain is that of its SSP form (:meth:`~models.transition.TransitionModel.as_ssp`): one
    more state, last, the terminal "stop" state (labels ``goal`` and ``stop``), entered with probability
    :math:`1 - d(i, u)`; ``R=? [F "goal"]`` at the other states is the discounted cost-to-go of the policy.

    Parameters
    ----------
    model : TransitionModel
    policy : int array, shape (n_states,)
        A control per state, ``-1`` where there is none (ignored at terminal states).
    path : path
        The ``.drn`` file (its folder is created if needed).
    initial : int or sequence of int, optional
        States labelled ``init`` (default: every state).

    Raises
    ------
    ModelError
        A policy of the wrong shape, outside the model's controls, or picking a disabled control.
    """
    mu = validated_policy(model, policy)
    init = _initial_mask(model, initial)
    stop = np.zeros(model.n_states, dtype=bool)
    if model.is_discounted:
        model, mu, init, stop = model.as_ssp(), np.append(mu, -1), np.append(init, False), np.append(stop, True)
    n, m = model.n_states, model.n_actions
    idle = mu < 0
    u = np.where(idle, 0, mu)
    loops = np.flatnonzero(idle)
    P = (sp.diags((~idle).astype(float)) @ model.P[np.arange(n, dtype=np.int64) * m + u]
         + sp.csr_matrix((np.ones(loops.size), (loops, loops)), shape=(n, n))).tocsr()
    P.eliminate_zeros()
    P.sort_indices()
    cost = np.where(idle, 0.0, model.cost[np.arange(n), u])
    hopeless = idle & ~model.terminal
    labels = (np.where(init, " init", "").astype(object) + np.where(model.terminal, " goal", "").astype(object)
              + np.where(hopeless, " hopeless", "").astype(object) + np.where(stop, " stop", "").astype(object))
    names = np.array([f"\taction {a}" for a in model.actions] + ["\taction __NOLABEL__"], dtype=object)
    head = np.array([f"state {i} [" for i in range(n)], dtype=object) + np.array(_strings(cost), dtype=object) + "]"
    state_text = (head + labels + "\n" + np.array(_valuation_comments(model), dtype=object) + "\n"
                  + names[np.where(idle, m, mu)] + "\n")
    entry = np.array(["\t\t" + j + " : " + p + "\n" for j, p in zip(_strings(P.indices), _strings(P.data))],
                     dtype=object)
    with atomic_text_file(path, encoding="utf-8") as fh:
        fh.write("// Exported by stmplan (models.export.export_policy_drn): the Markov chain of a policy;\n"
                 "// R=? [F \"goal\"] is its expected cost to the goal (state rewards: the stage costs)\n")
        builder = model.meta.get("builder")
        if isinstance(builder, str) and builder.isascii() and builder.isprintable():
            fh.write(f"// builder: {builder}\n")
        fh.write(f"@type: DTMC\n@value_type: double\n@parameters\n\n@reward_models\ncost\n"
                 f"@nr_states\n{n}\n@nr_choices\n{n}\n@model\n")
        for start in range(0, n, _CHUNK):
            stop_at = min(n, start + _CHUNK)
            lo, hi = int(P.indptr[start]), int(P.indptr[stop_at])
            per_state = np.split(entry[lo:hi], P.indptr[start + 1:stop_at] - lo)
            fh.write("".join(s + "".join(e) for s, e in zip(state_text[start:stop_at].tolist(), per_state)))
    return Path(path)


def export_policy(model: TransitionModel, result, out, *, fmt: str | None = None, basename: str = "model") -> list[Path]:
    """Write a solved model's optimal policy: its table (``.csv``, ``.json``, ``.parquet``) or its chain (``drn``).

    Parameters
    ----------
    model : TransitionModel
    result : models.solvers.SolveResult
        ``model``'s solution (its ``J`` and ``policy``).
    out : path
        The table's file (its suffix picks the format unless ``fmt`` is given), or, for ``fmt="drn"``, the folder
        that gets ``<basename>.drn`` (:func:`export_policy_drn`).
    fmt : {"csv", "json", "parquet", "drn"}, optional
        Default: the suffix of ``out``.

    Returns
    -------
    list of pathlib.Path
        The file written.

    Raises
    ------
    ModelError
        An unknown format or suffix; a result of another model; a model with no proper policy anywhere (every
        non-terminal state hopeless: ``J* = inf``), which has no policy to export. Nothing is written then.
    DependencyNotInstalled
        ``.parquet`` without pyarrow (the ``parquet`` extra).
    """
    out = Path(out)
    fmt = policy_output_format(out, fmt)
    J = np.asarray(result.J, dtype=float)
    if J.size != model.n_states:
        raise ModelError(f"this result has {J.size} states, the model {model.n_states}")
    live = ~np.asarray(model.terminal)
    if not np.isfinite(J[live]).any():
        why = (f"all {int(live.sum())} non-terminal states are hopeless (J* = inf)" if live.any()
               else "every state is terminal")
        raise ModelError(f"no proper policy anywhere: {why}, so there is no policy to export")
    if fmt == "drn":
        return [export_policy_drn(model, result.policy, out / f"{basename}.drn")]
    table = build_policy_table(model, J, result.policy, method=getattr(result, "method", ""))
    return [write_policy_table(table, out)]


def policy_output_format(out, fmt: str | None = None) -> str:
    """The format :func:`export_policy` writes to ``out``: ``fmt`` (one of :data:`POLICY_FORMATS`) or ``out``'s suffix.

    Checked before any work: an unknown format, a suffix that is not a table's, a table's suffix that disagrees
    with ``fmt``, or ``.parquet`` without pyarrow.

    Raises
    ------
    ModelError
        Those cases but the last.
    DependencyNotInstalled
        ``.parquet`` without pyarrow (the ``parquet`` extra).
    """
    if fmt is not None and fmt not in POLICY_FORMATS:
        raise ModelError(f"unknown policy export format {fmt!r}; choose one of {list(POLICY_FORMATS)}")
    if fmt == "drn":
        return fmt
    found = policy_table_format(out)
    if fmt is not None and found != fmt:
        raise ModelError(f"format {fmt!r} writes a file ending in .{fmt}, got {str(out)!r}")
    return found
