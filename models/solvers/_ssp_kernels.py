"""Compiled (numba) kernels of the stochastic engine: reachability, components, renumbering, sweeps, Q.

Imported lazily by :mod:`models.solvers.mpi` so that ``import planner`` stays fast.
The kernels that read the model take plain CSR arrays: ``indptr``/``indices``/``data`` of
``P`` (rows ``i * m + u``) and flat ``cost`` (``cost[i * m + u]``).

**Work rows.** The sweeps read the *work rows*: per live non-terminal state ``s`` (in sweep
order) only its allowed actions, ``sptr[s]:sptr[s + 1]`` (action ``wact[q]`` of row ``q``), each
row ``Q(s, q) = wcost[q] + sum_e wdat[e] J[widx[e]]`` with its self loop solved for and terminal
columns dropped (``wptr`` the row starts). A model with many disabled actions (a PRISM import)
then costs what its enabled rows cost. A policy ``mu`` is a work row per state.

**Discounted models** (``TransitionModel.discount``): the kernels that read the model's rows
take ``disc`` (flat per-row factors ``d(i, u)``, 1 at terminal and disabled rows) and ``leave``
(``disc < 1``), both of length 0 for an undiscounted model (one compiled specialisation for
both kinds; the undiscounted arithmetic is unchanged). A row with ``d < 1`` is read as the row of
the SSP form (``TransitionModel.as_ssp``): probabilities ``d p_ij(u)`` and an exit ``1 - d`` into a
cost-free terminal stop state. The work rows then hold ``d p`` already.

Every sum over a row runs in two interleaved chains (half the latency of one), in the same order
in every kernel, so that sweeps, checks and the fixed-width evaluation agree bit for bit.
"""

from __future__ import annotations

import numba as nb
import numpy as np

_OPTS = dict(cache=True, nogil=True, boundscheck=False, error_model="numpy")
#: Passes of :func:`policy_descends` after the first, over the states the first left unproven.
_DESCENT_PASSES = 3


@nb.njit(**_OPTS)
def compact_rows(indptr, n, m):
    """The model's non-empty rows (its enabled actions) as a row-grouped matrix (Storm's layout).

    Row ``q`` of the result is model row ``grow[q]``: state ``qstate[q]``, action ``cact[q]``, entries
    ``cptr[q]:cptr[q + 1]`` of the model's own ``indices`` / ``data`` (an empty row has none, so the
    entries of the other rows keep their places). State ``i`` owns rows ``gptr[i]:gptr[i + 1]``.
    A model with every action enabled needs none of this: its grouping is the identity
    (``gptr[i] = i * m``, ``cptr = indptr``, and ``cact``, ``qstate`` of length 0 tell the kernels so).
    Returns ``gptr, cptr, cact, qstate, grow``.
    """
    nq = 0
    for r in range(n * m):
        if indptr[r + 1] > indptr[r]:
            nq += 1
    gptr = np.empty(n + 1, dtype=np.int64)
    cptr = np.empty(nq + 1, dtype=np.int32)  # the callers check nnz < 2**31
    cact = np.empty(nq, dtype=np.int32)
    qstate = np.empty(nq, dtype=np.int32)
    grow = np.empty(nq, dtype=np.int64)
    q = 0
    for i in range(n):
        gptr[i] = q
        for u in range(m):
            r = i * m + u
            if indptr[r + 1] > indptr[r]:
                cptr[q] = indptr[r]
                cact[q] = u
                qstate[q] = i
                grow[q] = r
                q += 1
    gptr[n] = q
    cptr[nq] = indptr[n * m]
    return gptr, cptr, cact, qstate, grow


@nb.njit(**_OPTS)
def take_rows(a, grow):
    """``a[grow]`` (:func:`compact_rows`' model rows of the grouped rows) in one compiled pass."""
    out = np.empty(grow.size, dtype=a.dtype)
    for q in range(grow.size):
        out[q] = a[grow[q]]
    return out


@nb.njit(**_OPTS)
def has_cheap_row(ccost, qstate, m, terminal, zero):
    """Whether a grouped row of a non-terminal state costs at most ``zero`` (``qstate`` of length 0: the identity
    grouping, ``m`` rows per state)."""
    ident = qstate.size == 0
    for q in range(ccost.size):
        if ccost[q] <= zero and not terminal[q // m if ident else qstate[q]]:
            return True
    return False


@nb.njit(**_OPTS)
def reverse_entries(cptr, cidx, n, rrow):
    """Reverse adjacency over stored entries: for state ``j``, the rows ``q`` with ``p[q, j] > 0``.

    ``rrow`` (length nnz, int32) is filled; returns ``rptr``.
    """
    rptr = np.zeros(n + 1, dtype=np.int64)
    nq = cptr.size - 1
    for e in range(cptr[nq]):
        rptr[cidx[e] + 1] += 1
    for j in range(n):
        rptr[j + 1] += rptr[j]
    fill = rptr[:-1].copy()
    for q in range(nq):
        for e in range(cptr[q], cptr[q + 1]):
            j = cidx[e]
            rrow[fill[j]] = q
            fill[j] += 1
    return rptr


@nb.njit(**_OPTS)
def _backward_bfs(rptr, rrow, qstate, m, terminal, row_ok, live, order, level, leave, via):
    """BFS from the terminal set over reversed entries of rows with ``row_ok``; fills ``live``, ``order``, ``level``
    and ``via`` (the row through which each state was found; -1 for terminal states).

    Returns the number of states found (terminal states first in ``order``). With ``leave``
    (rows that also exit into the stop state of a discounted model; length 0 if none), the
    search from the terminal set comes first (``level`` = hops to it), then the states with a
    ``row_ok`` leaving row not found yet, one level above the last, and the search goes on from
    them: the same states as one search from the terminal set and the stop state, in an order
    (and levels) that still run outward from the terminal set.
    """
    n = terminal.size
    ident = qstate.size == 0
    k = 0
    for i in range(n):
        live[i] = False
    for i in range(n):
        if terminal[i]:
            live[i] = True
            level[i] = 0
            order[k] = i
            via[i] = -1
            k += 1
    head = 0
    for phase in range(2 if leave.size else 1):
        if phase == 1:  # the states with a leaving row not found yet, one level above the last
            top = level[order[k - 1]] + 1 if k > 0 else 1
            for q in range(leave.size):
                if leave[q] and row_ok[q]:
                    i = q // m if ident else qstate[q]
                    if not live[i]:
                        live[i] = True
                        level[i] = top
                        order[k] = i
                        via[i] = q
                        k += 1
        while head < k:  # breadth-first over reversed row_ok entries
            j = order[head]
            head += 1
            lj = level[j] + 1
            for e in range(rptr[j], rptr[j + 1]):
                q = rrow[e]
                if row_ok[q]:
                    i = q // m if ident else qstate[q]
                    if not live[i]:
                        live[i] = True
                        level[i] = lj
                        order[k] = i
                        via[i] = q
                        k += 1
    return k


@nb.njit(**_OPTS)
def prob1e(cptr, cidx, qstate, m, rptr, rrow, terminal, leave):
    """States that reach the terminal set almost surely under some policy (Storm's ``Prob1E``), and more.

    Rows of the grouped matrix (:func:`compact_rows`); ``leave``: rows that also exit into the stop
    state of a discounted model (length 0 if none).

    Returns
    -------
    live : bool (n,)
    allowed : bool (rows,)  the rows whose successors all lie in ``live``
    order : int64 (k,)  the live states in BFS order from the terminal set over allowed rows
    level : int32 (n,)  hop distance over allowed rows (valid on live states)
    """
    n = terminal.size
    nq = cptr.size - 1
    live = np.zeros(n, dtype=np.bool_)
    order = np.empty(n, dtype=np.int64)
    level = np.zeros(n, dtype=np.int32)
    allowed = np.ones(nq, dtype=np.bool_)
    via = np.full(n, -1, dtype=np.int64)
    ident = qstate.size == 0
    k = _backward_bfs(rptr, rrow, qstate, m, terminal, allowed, live, order, level, leave, via)
    while True:
        found_by = False  # whether a dropped row found its state: only then can the search find less
        for q in range(nq):
            if not allowed[q]:
                continue
            for e in range(cptr[q], cptr[q + 1]):
                if not live[cidx[e]]:
                    allowed[q] = False
                    i = q // m if ident else qstate[q]
                    found_by |= live[i] and via[i] == q
                    break
        # No dropped row found a state: the same search over the remaining rows finds the same states, in the
        # same order and at the same levels, so its next pass drops nothing more (firewire at delay 100: one
        # search of three skipped, 0.25 s).
        if not found_by:
            break
        before = k
        k = _backward_bfs(rptr, rrow, qstate, m, terminal, allowed, live, order, level, leave, via)
        if k == before:  # the new set is a subset of the old one: same size, same set, same allowed rows
            break
    return live, allowed, order[:k].copy(), level


@nb.njit(**_OPTS)
def level_order(order, level, terminal):
    """The non-terminal states of ``order`` (:func:`prob1e`'s live states) by hop distance ``level``, and within a
    level by the model's numbering, last first: the sweep order of the work states.

    A model explored forward from its initial state (every PRISM import, every breadth-first extraction)
    numbers the states nearer its absorbing end later, so within a level the last-numbered states tend to
    be the ones the others lead to (measured on firewire at delay 36: 6 backups per state instead of 22;
    mazes unchanged). A counting sort: two passes over the states.
    """
    n = terminal.size
    member = np.zeros(n, dtype=np.bool_)
    top = 0
    for i in order:
        if not terminal[i]:
            member[i] = True
            top = max(top, level[i])
    start = np.zeros(top + 2, dtype=np.int64)
    for i in range(n):
        if member[i]:
            start[level[i] + 1] += 1
    for v in range(top + 1):
        start[v + 1] += start[v]
    out = np.empty(start[top + 1], dtype=np.int64)
    for i in range(n - 1, -1, -1):
        if member[i]:
            v = level[i]
            out[start[v]] = i
            start[v] += 1
    return out


@nb.njit(**_OPTS)
def descending_policy(gptr, cptr, cidx, cdat, ccost, cact, allowed, live, terminal, level, disc):
    """Per live state the allowed action with the best ``cost / P(one hop closer)``: a proper policy.

    Every state moves with positive probability to a state of lower BFS level
    and never leaves the live set, so the policy reaches the terminal set
    almost surely. -1 at terminal and non-live states. With ``disc`` (per row, length > 0)
    the stop state (level 0) is closer too: ``P = d P(closer) + 1 - d``.
    """
    n = terminal.size
    mu = np.full(n, -1, dtype=np.int64)
    discounted = disc.size > 0
    ident = cact.size == 0
    for i in range(n):
        if terminal[i] or not live[i]:
            continue
        best = np.inf
        li = level[i]
        for q in range(gptr[i], gptr[i + 1]):
            if not allowed[q]:
                continue
            p = 0.0
            for e in range(cptr[q], cptr[q + 1]):
                if level[cidx[e]] < li:
                    p += cdat[e]
            if discounted:
                p = disc[q] * p + (1.0 - disc[q])
            if p > 0.0:
                w = (ccost[q] + 1e-300) / p
                if w < best:
                    best = w
                    mu[i] = q - gptr[i] if ident else cact[q]
    return mu


@nb.njit(**_OPTS)
def work_counts(gptr, cptr, cidx, cdat, allowed, work, new_id, terminal, disc, ell_slack):
    """Pass 1 of the work rows (:func:`work_rows`): each work state's first row and entry in sweep order, and the
    ELL width (0: CSR)."""
    n = new_id.size
    k = work.size
    discounted = disc.size > 0
    n_rows = np.zeros(n, dtype=np.int32)  # per model state, in its order
    n_ents = np.zeros(n, dtype=np.int64)
    widest = 0
    for i in range(n):  # pass 1: rows and entries per state (a pure self loop, d >= 1, gets no row)
        if new_id[i] < 0:
            continue
        c = 0
        f = 0
        for r in range(gptr[i], gptr[i + 1]):
            if not allowed[r]:
                continue
            d = 0.0
            g = 0
            for e in range(cptr[r], cptr[r + 1]):
                j = cidx[e]
                if j == i:
                    d += cdat[e]
                elif not terminal[j]:
                    g += 1
            if discounted:
                d *= disc[r]
            if d < 1.0:
                c += 1
                f += g
                widest = max(widest, g)
        n_rows[i] = c
        n_ents[i] = f
    sptr = np.empty(k + 1, dtype=np.int64)
    ent0 = np.empty(k + 1, dtype=np.int64)
    sptr[0] = 0
    ent0[0] = 0
    for s in range(k):
        i = work[s]
        sptr[s + 1] = sptr[s] + n_rows[i]
        ent0[s + 1] = ent0[s] + n_ents[i]
    nq = sptr[k]
    # ELL (every row padded to the widest: fixed trip counts) unless the padding would cost much memory.
    if widest in (1, 3):  # padded to a fixed width (FIXED_WIDTHS): written-out sums beat the loop
        widest += 1
    width = widest if widest > 0 and widest * nq <= ell_slack * ent0[k] + nq else 0
    if width > 0:
        for s in range(k + 1):
            ent0[s] = sptr[s] * width
    return sptr, ent0, width


@nb.njit(**_OPTS)
def _runs_backward(new_id):
    """Whether more consecutive states of the model's numbering lie one sweep position apart backwards than
    forwards (a model explored forward, ordered by :func:`level_order`)."""
    back = 0
    ahead = 0
    for i in range(new_id.size - 1):
        if new_id[i] >= 0 and new_id[i + 1] >= 0:
            d = new_id[i + 1] - new_id[i]
            back += d == -1
            ahead += d == 1
    return back > ahead


@nb.njit(**_OPTS)
def work_rows(gptr, cptr, cidx, cdat, ccost, cact, allowed, new_id, level, terminal, disc, sptr, ent0, width,
              max_scale):
    """The work states' allowed rows in sweep order, columns renumbered, self loops solved for, terminal columns
    dropped; and a proper start policy.

    Rows of the grouped matrix (:func:`compact_rows`), ``allowed`` per row. ``new_id[j]``: the sweep
    position of work state ``j`` (-1 for terminal states, whose value is 0). Row ``q`` of state ``s`` holds
    ``Q(s, wact[q]) = wcost[q] + sum_e wdat[e] * J[widx[e]]`` over the other work states, the
    self-loop probability ``d`` solved for (cost and probabilities scaled by ``1 / (1 - d)``), so
    that a Gauss-Seidel backup is exact in ``J(s)``. Pure self loops (``d >= 1``: never strictly
    better than another action) are left out. ``disc`` (length 0 if none): the rows of a
    discounted model's SSP form, whose stop state is terminal. The start policy ``mu`` (a work row
    per state) is :func:`descending_policy`'s, a proper one.

    Pass 2, after :func:`work_counts` (``sptr``, ``ent0``, ``width``): the model read in its own order,
    each state's rows written at its sweep position (faster than reading in sweep order), last state
    first if :func:`_runs_backward` (1.35x faster on firewire at delay 36; on a 1e6 maze, where it
    does not hold, first state first is 1.15x faster); ``width > 0``: ELL rows, padded with probability
    0 on the row's own state (``wptr[q] = q * width``). Returns ``sptr, wact, wptr, widx, wdat, wcost,
    wexit, mu`` (``wexit[q]``: the row enters the terminal set or the stop state), the band (largest
    ``|j - s|``) and the mean positive ``wcost`` of rows whose self loop scales their cost by at most
    ``max_scale`` (0 if none): the start's cost per step.
    """
    n = new_id.size
    k = sptr.size - 1
    nq = sptr[k]
    discounted = disc.size > 0
    ident = cact.size == 0
    wact = np.empty(nq, dtype=np.int32)
    wptr = np.empty(nq + 1, dtype=np.int64)
    wptr[nq] = ent0[k]
    widx = np.empty(ent0[k], dtype=np.int32)  # the caller checks k < 2**31
    wdat = np.empty(ent0[k], dtype=np.float64)
    wcost = np.empty(nq, dtype=np.float64)
    wexit = np.zeros(nq, dtype=np.bool_)
    mu = np.full(k, -1, dtype=np.int64)
    band = 0
    c_sum, c_count = 0.0, 0
    back = _runs_backward(new_id)
    for ii in range(n):  # pass 2: fill, in the direction whose writes run forward more often
        i = n - 1 - ii if back else ii
        s = new_id[i]
        if s < 0:
            continue
        li = level[i]
        q = sptr[s]
        f = ent0[s]
        best = np.inf
        for r in range(gptr[i], gptr[i + 1]):
            if not allowed[r]:
                continue
            a, z = cptr[r], cptr[r + 1]
            d = 0.0
            for e in range(a, z):
                if cidx[e] == i:
                    d += cdat[e]
            dr = disc[r] if discounted else 1.0
            d *= dr
            if d >= 1.0:
                continue
            sc = 1.0 / (1.0 - d)
            exits = dr < 1.0
            closer = 0.0
            wptr[q] = f
            for e in range(a, z):
                j = cidx[e]
                if j == i:
                    continue
                if level[j] < li:
                    closer += cdat[e]
                if terminal[j]:
                    exits = True
                    continue
                t = new_id[j]
                p = cdat[e] * dr if discounted else cdat[e]
                widx[f] = t
                wdat[f] = p * sc
                f += 1
                band = max(band, abs(t - s))
            if width > 0:
                while f < wptr[q] + width:  # ELL padding: probability 0 on the row's own state
                    widx[f] = s
                    wdat[f] = 0.0
                    f += 1
            if discounted:
                closer = dr * closer + (1.0 - dr)
            if closer > 0.0:
                w = (ccost[r] + 1e-300) / closer
                if w < best:
                    best = w
                    mu[s] = q
            wact[q] = r - gptr[i] if ident else cact[r]
            c = ccost[r] * sc
            wcost[q] = c
            wexit[q] = exits
            if c > 0.0 and sc <= max_scale:
                c_sum += c
                c_count += 1
            q += 1
    return sptr, wact, wptr, widx, wdat, wcost, wexit, mu, band, c_sum / c_count if c_count else 0.0


@nb.njit(**_OPTS)
def cycle_cover(sptr, wptr, widx, wdat):
    """How many work states can lie on a cycle at most: those inside some interval ``[s, t]`` of an entry of
    positive weight from position ``s`` up to a later position ``t > s``.

    A cycle must climb from its lowest sweep position to its highest, and every position in between is
    crossed upwards by one of its entries, so each state of a cycle (of a strongly connected component of
    more than one state) lies in such an interval; a state outside every interval is a component of its
    own. One sequential pass over the work rows: on a protocol model explored forward (csma2) the bound
    is a small share of the states, on a maze it is all of them.
    """
    k = sptr.size - 1
    c = 0
    reach = -1  # the highest position an upward entry from an earlier (or this) position reaches
    for s in range(k):
        for q in range(sptr[s], sptr[s + 1]):
            for e in range(wptr[q], wptr[q + 1]):
                t = widx[e]
                if t > reach and t > s and wdat[e] > 0.0:
                    reach = t
        if reach >= s:
            c += 1
    return c


@nb.njit(**_OPTS)
def work_components(sptr, wptr, widx):
    """Strongly connected components of the work states over their work rows (Tarjan, without recursion).

    A component is completed after every component it reaches, so the ids (0, 1, ...) run
    downstream first: a row of a state of component ``c`` reaches only states of components
    ``<= c`` (the terminal set is not in the work rows). Returns ``comp`` (int32, per state) and
    the number of components.
    """
    k = sptr.size - 1
    ept = np.empty(k + 1, dtype=np.int64)  # each state's entries: one lookup per state instead of two
    for s in range(k + 1):
        ept[s] = wptr[sptr[s]]
    done = np.int32(2**31 - 1)  # the index of a finished state: never lowers a low link
    index = np.full(k, -1, dtype=np.int32)
    low = np.empty(k, dtype=np.int32)
    comp = np.empty(k, dtype=np.int32)
    stack = np.empty(k, dtype=np.int32)
    call_v = np.empty(k, dtype=np.int32)
    call_e = np.empty(k, dtype=np.int64)
    sp = 0
    counter = 0
    ncomp = 0
    for root in range(k):
        if index[root] >= 0:
            continue
        index[root] = counter
        low[root] = counter
        counter += 1
        stack[sp] = root
        sp += 1
        call_v[0] = root
        call_e[0] = ept[root]
        depth = 1
        while depth > 0:
            v = call_v[depth - 1]
            e = call_e[depth - 1]
            end = ept[v + 1]
            pushed = False
            while e < end:
                w = widx[e]
                e += 1
                iw = index[w]
                if iw < 0:
                    call_e[depth - 1] = e
                    index[w] = counter
                    low[w] = counter
                    counter += 1
                    stack[sp] = w
                    sp += 1
                    call_v[depth] = w
                    call_e[depth] = ept[w]
                    depth += 1
                    pushed = True
                    break
                if iw < low[v]:
                    low[v] = iw
            if pushed:
                continue
            depth -= 1
            if low[v] == index[v]:
                while True:
                    sp -= 1
                    w = stack[sp]
                    index[w] = done
                    comp[w] = ncomp
                    if w == v:
                        break
                ncomp += 1
            if depth > 0:
                parent = call_v[depth - 1]
                if low[v] < low[parent]:
                    low[parent] = low[v]
    return comp, ncomp


@nb.njit(**_OPTS)
def _component_positions(comp, ncomp):
    """Each component's first position (``cstart``), the old position of every new state (``perm``) and the new
    position of every old one (``newpos``): components contiguous in their order, the old order within each."""
    k = comp.size
    cstart = np.zeros(ncomp + 1, dtype=np.int64)
    for s in range(k):
        cstart[comp[s] + 1] += 1
    for c in range(ncomp):
        cstart[c + 1] += cstart[c]
    fill = cstart[:-1].copy()
    perm = np.empty(k, dtype=np.int64)
    newpos = np.empty(k, dtype=np.int32)
    for s in range(k):
        t = fill[comp[s]]
        fill[comp[s]] += 1
        perm[t] = s
        newpos[s] = t
    return cstart, perm, newpos


@nb.njit(**_OPTS)
def permute_work(sptr, wact, wptr, widx, wdat, wcost, wexit, mu, comp, ncomp):
    """The work rows renumbered component by component (downstream first, the old order within each), in one
    pass that copies every array at once (for small work rows; large ones go one array at a time, from
    :func:`permute_plan`).

    Returns the new ``sptr, wact, wptr, widx, wdat, wcost, wexit, mu``, the old position of every
    new one (``perm``), each component's first position (``cstart``) and the band, the largest
    ``|j - s|`` over the entries between two states of one component.
    """
    k = sptr.size - 1
    cstart, perm, newpos = _component_positions(comp, ncomp)
    nq = wact.size
    sptr2 = np.empty(k + 1, dtype=np.int64)
    wact2 = np.empty(nq, dtype=np.int32)
    wptr2 = np.empty(nq + 1, dtype=np.int64)
    widx2 = np.empty(widx.size, dtype=np.int32)
    wdat2 = np.empty(wdat.size, dtype=np.float64)
    wcost2 = np.empty(nq, dtype=np.float64)
    wexit2 = np.empty(nq, dtype=np.bool_)
    mu2 = np.empty(k, dtype=np.int64)
    q2 = 0
    f2 = 0
    band = 0
    for t in range(k):
        s = perm[t]
        sptr2[t] = q2
        lo = cstart[comp[s]]
        mu2[t] = q2 + (mu[s] - sptr[s])
        for q in range(sptr[s], sptr[s + 1]):
            wact2[q2] = wact[q]
            wcost2[q2] = wcost[q]
            wexit2[q2] = wexit[q]
            wptr2[q2] = f2
            for e in range(wptr[q], wptr[q + 1]):
                j = newpos[widx[e]]
                widx2[f2] = j
                wdat2[f2] = wdat[e]
                f2 += 1
                if j >= lo and abs(j - t) > band:
                    band = abs(j - t)
            q2 += 1
    sptr2[k] = q2
    wptr2[nq] = f2
    return sptr2, wact2, wptr2, widx2, wdat2, wcost2, wexit2, mu2, perm, cstart, band


@nb.njit(**_OPTS)
def permute_plan(sptr, wptr, mu, comp, ncomp):
    """The work rows' renumbering component by component (downstream first, the old order within each).

    Returns the old position of every new state (``perm``), the new position of every old one (``newpos``),
    each component's first position (``cstart``), every new state's first row (``sptr``) and first entry
    (``eptr``) and the new ``mu``. The rows' arrays follow one at a time (:func:`permute_blocks`,
    :func:`renumber_entries`, :func:`permute_wptr`), and only per-state arrays are made beside them.
    """
    k = sptr.size - 1
    cstart, perm, newpos = _component_positions(comp, ncomp)
    sptr2 = np.empty(k + 1, dtype=np.int64)
    eptr = np.empty(k + 1, dtype=np.int64)
    mu2 = np.empty(k, dtype=np.int64)
    q2 = 0
    f2 = 0
    for t in range(k):
        s = perm[t]
        sptr2[t] = q2
        eptr[t] = f2
        mu2[t] = q2 + (mu[s] - sptr[s])
        q2 += sptr[s + 1] - sptr[s]
        f2 += wptr[sptr[s + 1]] - wptr[sptr[s]]
    sptr2[k] = q2
    eptr[k] = f2
    return perm, newpos, cstart, sptr2, eptr, mu2


@nb.njit(**_OPTS)
def permute_blocks(a, ptr, inner, new_ptr, perm):
    """An array of the work rows in the order of :func:`permute_plan`: each state's block, ``a[inner[ptr[s]] :
    inner[ptr[s + 1]]]``, written from ``new_ptr[t]`` for its new position ``t``. Entry arrays (``widx``,
    ``wdat``): ``ptr = sptr``, ``inner = wptr``; row arrays (``wact``, ``wcost``, ``wexit``): ``ptr`` the
    identity, ``inner = sptr``."""
    out = np.empty(a.size, dtype=a.dtype)
    for t in range(perm.size):
        s = perm[t]
        f = new_ptr[t]
        for e in range(inner[ptr[s]], inner[ptr[s + 1]]):
            out[f] = a[e]
            f += 1
    return out


@nb.njit(**_OPTS)
def renumber_entries(widx, newpos, eptr, cstart):
    """``widx`` (already in the new order) renumbered in place to the new positions; returns the band, the
    largest ``|j - s|`` over the entries between two states of one component."""
    band = 0
    c = 0
    for t in range(eptr.size - 1):
        while cstart[c + 1] <= t:
            c += 1
        lo = cstart[c]
        for e in range(eptr[t], eptr[t + 1]):
            j = newpos[widx[e]]
            widx[e] = j
            if j >= lo and abs(j - t) > band:
                band = abs(j - t)
    return band


@nb.njit(**_OPTS)
def permute_wptr(sptr, wptr, sptr2, eptr, perm):
    """Every new row's first entry (the new ``wptr``) in the order of :func:`permute_plan`."""
    nq = sptr2[-1]
    wptr2 = np.empty(nq + 1, dtype=np.int64)
    for t in range(perm.size):
        q = sptr[perm[t]]
        f = eptr[t]
        for q2 in range(sptr2[t], sptr2[t + 1]):
            wptr2[q2] = f
            f += wptr[q + 1] - wptr[q]
            q += 1
    wptr2[nq] = eptr[-1]
    return wptr2


@nb.njit(**_OPTS)
def bellman_sweep(sptr, wptr, widx, wdat, wcost, J, mu, improve_rtol, lo, hi):
    """One Gauss-Seidel Bellman sweep of states ``lo:hi`` in place: ``J(s) = min_q Q(s, q)``.

    ``mu`` switches to the minimiser only on a strict improvement (by more than
    ``improve_rtol * (1 + |Q(s, mu(s))|)``). Returns (max |change|, switches).
    """
    change = 0.0
    switches = 0
    for s in range(lo, hi):
        best = np.inf
        bq = -1
        qcur = np.inf
        cur = mu[s]
        for q in range(sptr[s], sptr[s + 1]):
            acc = wcost[q]
            acc2 = 0.0
            e = wptr[q]
            end = wptr[q + 1]
            while e + 1 < end:
                acc += wdat[e] * J[widx[e]]
                acc2 += wdat[e + 1] * J[widx[e + 1]]
                e += 2
            if e < end:
                acc += wdat[e] * J[widx[e]]
            acc += acc2
            if q == cur:
                qcur = acc
            if acc < best:
                best = acc
                bq = q
        if bq != cur and best < qcur - improve_rtol * (1.0 + abs(qcur)):
            mu[s] = bq
            switches += 1
        d = abs(best - J[s])
        if d > change:
            change = d
        J[s] = best
    return change, switches


@nb.njit(**_OPTS)
def improve(sptr, wptr, widx, wdat, wcost, J, mu, improve_rtol, lo, hi):
    """Howard's improvement at fixed ``J`` over states ``lo:hi``: returns (switches, max_s |min_q Q - J(s)|)."""
    switches = 0
    res = 0.0
    for s in range(lo, hi):
        best = np.inf
        bq = -1
        qcur = np.inf
        cur = mu[s]
        for q in range(sptr[s], sptr[s + 1]):
            acc = wcost[q]
            acc2 = 0.0
            e = wptr[q]
            end = wptr[q + 1]
            while e + 1 < end:
                acc += wdat[e] * J[widx[e]]
                acc2 += wdat[e + 1] * J[widx[e + 1]]
                e += 2
            if e < end:
                acc += wdat[e] * J[widx[e]]
            acc += acc2
            if q == cur:
                qcur = acc
            if acc < best:
                best = acc
                bq = q
        if bq != cur and best < qcur - improve_rtol * (1.0 + abs(qcur)):
            mu[s] = bq
            switches += 1
        d = abs(best - J[s])
        if d > res:
            res = d
    return switches, res


@nb.njit(**_OPTS)
def bellman_check(sptr, wptr, widx, wdat, wcost, J, mu, lo, hi):
    """Jacobi pass (no update) over ``lo:hi``: max of ``|min_q Q - J|`` and of ``|Q(s, mu(s)) - J|``."""
    res = 0.0
    res_mu = 0.0
    for s in range(lo, hi):
        best = np.inf
        for q in range(sptr[s], sptr[s + 1]):
            acc = wcost[q]
            acc2 = 0.0
            e = wptr[q]
            end = wptr[q + 1]
            while e + 1 < end:
                acc += wdat[e] * J[widx[e]]
                acc2 += wdat[e + 1] * J[widx[e + 1]]
                e += 2
            if e < end:
                acc += wdat[e] * J[widx[e]]
            acc += acc2
            if acc < best:
                best = acc
            if q == mu[s]:
                d = abs(acc - J[s])
                if d > res_mu:
                    res_mu = d
        d = abs(best - J[s])
        if d > res:
            res = d
    return res, res_mu


@nb.njit(**_OPTS)
def _eval_sweep(wptr, widx, wdat, wcost, J, mu, lo, hi, omega):
    """One SOR sweep (``omega = 1``: Gauss-Seidel) of ``J = Q(., mu)`` over ``lo:hi`` on the work rows."""
    c = 0.0
    for s in range(lo, hi):
        acc = wcost[mu[s]]
        acc2 = 0.0
        e = wptr[mu[s]]
        end = wptr[mu[s] + 1]
        while e + 1 < end:
            acc += wdat[e] * J[widx[e]]
            acc2 += wdat[e + 1] * J[widx[e + 1]]
            e += 2
        if e < end:
            acc += wdat[e] * J[widx[e]]
        acc += acc2
        d = omega * (acc - J[s])
        J[s] += d
        d = abs(d)
        if d > c:
            c = d
    return c


@nb.njit(**_OPTS)
def _solve_cycle(sptr, wptr, widx, wdat, wcost, J, mu, lo, hi, improve_rtol, tol, eval_sweeps, final_change,
                 max_sweeps):
    """Modified policy iteration on one component ``lo:hi`` to machine precision (its exits are final).

    Rounds of one Bellman sweep and ``eval_sweeps`` evaluation sweeps; once a Bellman sweep switches
    nothing and changes ``J`` by at most ``final_change``, the policy is swept until a sweep changes
    ``J`` by a few ulps of ``max J`` (or stalls), and the component's Bellman residual must be within
    ``tol``. Returns (done, Bellman sweeps, evaluation sweeps); not done after ``max_sweeps`` sweeps.
    """
    rounds = 0
    sweeps = 0
    rtol = improve_rtol
    while rounds + sweeps < max_sweeps:
        change, switches = bellman_sweep(sptr, wptr, widx, wdat, wcost, J, mu, rtol, lo, hi)
        rounds += 1
        if switches or change > final_change:
            for _ in range(eval_sweeps):
                sweeps += 1
                if _eval_sweep(wptr, widx, wdat, wcost, J, mu, lo, hi, 1.0) == 0.0:
                    break
            continue
        top = 0.0
        for s in range(lo, hi):
            top = max(top, J[s])
        tol_eval = 8.0 * 2.220446049250313e-16 * (1.0 + top)
        lowest = np.inf
        stall = 0
        exact = False
        while rounds + sweeps < max_sweeps:
            last = _eval_sweep(wptr, widx, wdat, wcost, J, mu, lo, hi, 1.0)
            sweeps += 1
            if last <= tol_eval:
                exact = True
                break
            if last < lowest:
                lowest = last
                stall = 0
            else:
                stall += 1
                if stall >= 16:  # no new lowest change in 16 sweeps: as exact as doubles get
                    exact = True
                    break
        if not exact:  # out of budget before machine precision: a slowly mixing component, for the caller
            return False, rounds, sweeps
        res, _ = bellman_check(sptr, wptr, widx, wdat, wcost, J, mu, lo, hi)
        if res <= tol:
            return True, rounds, sweeps
        # Improvements below improve_rtol * (1 + J) but above tol / 2 must be taken, rounding noise must not.
        rtol = min(rtol, 0.5 * tol / (1.0 + top))
    return False, rounds, sweeps


@nb.njit(**_OPTS)
def solve_chain(sptr, wptr, widx, wdat, wcost, cstart, c, small_max, J, mu, improve_rtol, tol, eval_sweeps,
                final_change, max_sweeps):
    """Components ``c, c + 1, ...`` in order until one larger than ``small_max`` states (or one not done).

    A single state (its self loop solved for) takes one exact backup; a component of at most
    ``small_max`` states :func:`_solve_cycle`. Returns (the first component left, most Bellman
    sweeps of one component, backups).
    """
    ncomp = cstart.size - 1
    backups = 0
    most = 0
    while c < ncomp:
        lo = cstart[c]
        hi = cstart[c + 1]
        if hi - lo == 1:
            best = np.inf
            bq = mu[lo]
            for q in range(sptr[lo], sptr[lo + 1]):
                acc = wcost[q]
                acc2 = 0.0
                e = wptr[q]
                end = wptr[q + 1]
                while e + 1 < end:
                    acc += wdat[e] * J[widx[e]]
                    acc2 += wdat[e + 1] * J[widx[e + 1]]
                    e += 2
                if e < end:
                    acc += wdat[e] * J[widx[e]]
                acc += acc2
                if acc < best:
                    best = acc
                    bq = q
            J[lo] = best
            mu[lo] = bq
            backups += 1
            most = max(most, 1)
            c += 1
            continue
        if hi - lo > small_max:
            break
        done, rounds, sweeps = _solve_cycle(sptr, wptr, widx, wdat, wcost, J, mu, lo, hi, improve_rtol, tol,
                                            eval_sweeps, final_change, max_sweeps)
        backups += (rounds + sweeps) * (hi - lo)
        if not done:
            break
        most = max(most, rounds)
        c += 1
    return c, most, backups


@nb.njit(**_OPTS)
def policy_rows(wptr, widx, wdat, wcost, mu, lo, hi, width):
    """Rows of the policy over states ``lo:hi`` (one per state): ``J = g + sum_e pdat[e] * J[pidx[e]]``.

    ``width > 0`` (ELL work rows of that width): ELL rows of the same width, so that a Bellman
    sweep can replace a row in place; else CSR (``pptr``). Returns ``pptr, pidx, pdat, g, width``.
    """
    k = hi - lo
    pptr = np.zeros(k + 1, dtype=np.int64)
    for s in range(lo, hi):
        q = mu[s]
        pptr[s - lo + 1] = pptr[s - lo] + (width if width > 0 else wptr[q + 1] - wptr[q])
    pidx = np.empty(pptr[k], dtype=widx.dtype)
    pdat = np.empty(pptr[k], dtype=np.float64)
    g = np.empty(k, dtype=np.float64)
    for s in range(lo, hi):
        q = mu[s]
        g[s - lo] = wcost[q]
        f = pptr[s - lo]
        for e in range(wptr[q], wptr[q + 1]):
            pidx[f] = widx[e]
            pdat[f] = wdat[e]
            f += 1
        while f < pptr[s - lo + 1]:
            pidx[f] = s
            pdat[f] = 0.0
            f += 1
    return pptr, pidx, pdat, g, width


#: ELL widths whose loops are written out (rows of 1 or 3 entries at most are padded to the next, see
#: :func:`work_counts`; wider rows run a loop of the same sum order). Each width is a loop of its own in one
#: function: numba compiles it once.
FIXED_WIDTHS = (2, 4)


@nb.njit(**_OPTS)
def _take_row(widx, wdat, wcost, width, q, t, pidx, pdat, g):
    """Work row ``q`` (ELL, ``width`` entries) as the policy's row ``t`` (a switch: rare, so a call)."""
    g[t] = wcost[q]
    for w in range(width):
        pidx[t * width + w] = widx[q * width + w]
        pdat[t * width + w] = wdat[q * width + w]


@nb.njit(**_OPTS)
def bellman_sweep_ell(sptr, widx, wdat, wcost, width, J, mu, improve_rtol, lo, hi, pidx, pdat, g):
    """:func:`bellman_sweep` on ELL work rows (``width`` entries each); the policy's ELL rows over ``lo:hi``
    (``pidx``, ``pdat``, ``g``, from :func:`policy_rows`) follow every switch in place.

    The row sums of :data:`FIXED_WIDTHS` are written out, no inner loop (measured 1.7x faster sweeps than one
    loop with the width a variable); the engine's two-chain sum order throughout.
    """
    change = 0.0
    switches = 0
    if width == 4:
        for s in range(lo, hi):
            best = np.inf
            bq = -1
            qcur = np.inf
            cur = mu[s]
            for q in range(sptr[s], sptr[s + 1]):
                b = q * 4
                acc = wcost[q]
                acc += wdat[b] * J[widx[b]]
                acc2 = wdat[b + 1] * J[widx[b + 1]]
                acc += wdat[b + 2] * J[widx[b + 2]]
                acc2 += wdat[b + 3] * J[widx[b + 3]]
                acc += acc2
                if q == cur:
                    qcur = acc
                if acc < best:
                    best = acc
                    bq = q
            if bq != cur and best < qcur - improve_rtol * (1.0 + abs(qcur)):
                mu[s] = bq
                switches += 1
                _take_row(widx, wdat, wcost, 4, bq, s - lo, pidx, pdat, g)
            d = abs(best - J[s])
            if d > change:
                change = d
            J[s] = best
    elif width == 2:
        for s in range(lo, hi):
            best = np.inf
            bq = -1
            qcur = np.inf
            cur = mu[s]
            for q in range(sptr[s], sptr[s + 1]):
                b = q * 2
                acc = wcost[q]
                acc += wdat[b] * J[widx[b]]
                acc2 = wdat[b + 1] * J[widx[b + 1]]
                acc += acc2
                if q == cur:
                    qcur = acc
                if acc < best:
                    best = acc
                    bq = q
            if bq != cur and best < qcur - improve_rtol * (1.0 + abs(qcur)):
                mu[s] = bq
                switches += 1
                _take_row(widx, wdat, wcost, 2, bq, s - lo, pidx, pdat, g)
            d = abs(best - J[s])
            if d > change:
                change = d
            J[s] = best
    else:
        for s in range(lo, hi):
            best = np.inf
            bq = -1
            qcur = np.inf
            cur = mu[s]
            for q in range(sptr[s], sptr[s + 1]):
                b = q * width
                acc = wcost[q] + wdat[b] * J[widx[b]]
                acc2 = wdat[b + 1] * J[widx[b + 1]]
                for w in range(2, width - 1, 2):
                    acc += wdat[b + w] * J[widx[b + w]]
                    acc2 += wdat[b + w + 1] * J[widx[b + w + 1]]
                if width % 2:
                    acc += wdat[b + width - 1] * J[widx[b + width - 1]]
                acc += acc2
                if q == cur:
                    qcur = acc
                if acc < best:
                    best = acc
                    bq = q
            if bq != cur and best < qcur - improve_rtol * (1.0 + abs(qcur)):
                mu[s] = bq
                switches += 1
                _take_row(widx, wdat, wcost, width, bq, s - lo, pidx, pdat, g)
            d = abs(best - J[s])
            if d > change:
                change = d
            J[s] = best
    return change, switches


@nb.njit(**_OPTS)
def _policy_block(pidx, pdat, g, width, J, lo, a, z, c, omega):
    """One SOR pass (``omega = 1``: Gauss-Seidel) of ``J = g + P_mu J`` over the ELL policy rows ``a:z`` (state
    ``lo + a`` ...); returns the max |change| and ``c``, whichever is larger. The row sums of
    :data:`FIXED_WIDTHS` written out (see :func:`bellman_sweep_ell`)."""
    if width == 4 and omega == 1.0:
        for t in range(a, z):
            b = t * 4
            acc = g[t]
            acc += pdat[b] * J[pidx[b]]
            acc2 = pdat[b + 1] * J[pidx[b + 1]]
            acc += pdat[b + 2] * J[pidx[b + 2]]
            acc2 += pdat[b + 3] * J[pidx[b + 3]]
            acc += acc2
            s = lo + t
            d = abs(acc - J[s])
            J[s] = acc
            if d > c:
                c = d
    elif width == 2 and omega == 1.0:
        for t in range(a, z):
            b = t * 2
            acc = g[t]
            acc += pdat[b] * J[pidx[b]]
            acc2 = pdat[b + 1] * J[pidx[b + 1]]
            acc += acc2
            s = lo + t
            d = abs(acc - J[s])
            J[s] = acc
            if d > c:
                c = d
    else:  # over-relaxed, or wider rows (width >= 2)
        for t in range(a, z):
            b = t * width
            acc = g[t] + pdat[b] * J[pidx[b]]
            acc2 = pdat[b + 1] * J[pidx[b + 1]]
            for w in range(2, width - 1, 2):
                acc += pdat[b + w] * J[pidx[b + w]]
                acc2 += pdat[b + w + 1] * J[pidx[b + w + 1]]
            if width % 2:
                acc += pdat[b + width - 1] * J[pidx[b + width - 1]]
            acc += acc2
            s = lo + t
            d = omega * (acc - J[s])
            J[s] += d
            d = abs(d)
            if d > c:
                c = d
    return c


@nb.njit(**_OPTS)
def _csr_block(pptr, pidx, pdat, g, J, lo, a, z, c, omega):
    """:func:`_policy_block` on CSR policy rows (the engine's two-chain sum order)."""
    for t in range(a, z):
        acc = g[t]
        acc2 = 0.0
        e = pptr[t]
        end = pptr[t + 1]
        while e + 1 < end:
            acc += pdat[e] * J[pidx[e]]
            acc2 += pdat[e + 1] * J[pidx[e + 1]]
            e += 2
        if e < end:
            acc += pdat[e] * J[pidx[e]]
        acc += acc2
        s = lo + t
        if omega == 1.0:
            d = abs(acc - J[s])
            J[s] = acc
        else:
            d = omega * (acc - J[s])
            J[s] += d
            d = abs(d)
        if d > c:
            c = d
    return c


@nb.njit(**_OPTS)
def policy_sweeps(pptr, pidx, pdat, g, width, J, lo, n_sweeps, tol, omega, block, depth):
    """Up to ``n_sweeps`` SOR sweeps of ``J = g + P_mu J`` over states ``lo:lo + g.size``, pipelined.

    ``depth`` sweeps run together over blocks of ``block`` states, sweep ``t + 1`` one block
    behind sweep ``t``; with ``block`` greater than the band (:func:`work_rows`), every update
    reads exactly the values a plain Gauss-Seidel sweep would read, so the result is the same, but
    the rows are read from memory once per ``depth`` sweeps (``block < 1``: plain sweeps). Stops
    after the group of sweeps in which a sweep's change was <= ``tol``. Returns (sweeps, last
    max change). ``width`` 0: CSR rows.
    """
    k = g.size
    if block >= k or block < 1:
        block = max(k, 1)
        depth = 1
    nblocks = (k + block - 1) // block
    done = 0
    last = np.inf
    ch = np.zeros(depth)
    while done < n_sweeps:
        d_t = min(depth, n_sweeps - done)
        for t in range(d_t):
            ch[t] = 0.0
        for step in range(nblocks + d_t - 1):
            for t in range(d_t):
                b = step - t
                if b < 0 or b >= nblocks:
                    continue
                a = b * block
                z = min(k, a + block)
                if width > 0:
                    ch[t] = _policy_block(pidx, pdat, g, width, J, lo, a, z, ch[t], omega)
                else:
                    ch[t] = _csr_block(pptr, pidx, pdat, g, J, lo, a, z, ch[t], omega)
        done += d_t
        last = ch[d_t - 1]
        stop = False
        for t in range(d_t):
            if ch[t] <= tol:
                stop = True
        if stop:
            break
    return done, last


@nb.njit(**_OPTS)
def policy_row_residual(wptr, widx, wdat, wcost, mu, J):
    """``max_s |Q(s, mu(s)) - J(s)|`` (a Jacobi pass on the work rows, no update), ``min g``, ``max g`` and the
    widest policy row (``g`` the policy's costs)."""
    res = 0.0
    g_min = np.inf
    g_max = -np.inf
    width = 0
    for s in range(J.size):
        q = mu[s]
        acc = wcost[q]
        acc2 = 0.0
        e = wptr[q]
        end = wptr[q + 1]
        while e + 1 < end:
            acc += wdat[e] * J[widx[e]]
            acc2 += wdat[e + 1] * J[widx[e + 1]]
            e += 2
        if e < end:
            acc += wdat[e] * J[widx[e]]
        acc += acc2
        d = abs(acc - J[s])
        if d > res:
            res = d
        g_min = min(g_min, wcost[q])
        g_max = max(g_max, wcost[q])
        width = max(width, wptr[q + 1] - wptr[q])
    return res, g_min, g_max, width


@nb.njit(**_OPTS)
def policy_descends(wptr, widx, wdat, wcost, wexit, mu):
    """Whether every work state's policy row enters the terminal set (or the stop state) or moves with positive
    probability to a state proven so: a proof that ``mu`` is proper, in one pass in sweep order and at most
    :data:`_DESCENT_PASSES` more over the states it left unproven (each pass stops when it proves none).

    From any proven state, such steps form a path of positive probability to a row that exits, so the
    policy leaves the work states with positive probability from each of them, and (finitely many
    states) almost surely. The sweep order runs outward from the terminal set, so on models explored
    forward (every PRISM model measured) the optimal policy passes the first pass or the second
    (firewire at delay 100: 4,956 of 3.6M states left by the first); a maze's often does not, and then
    :func:`policy_is_proper` decides.
    """
    k = mu.size
    ok = np.zeros(k, dtype=np.bool_)
    left = np.empty(k // 8 + 1, dtype=np.int64)  # more than k // 8 left: no proof here (below)
    n_left = 0
    for s in range(k):
        q = mu[s]
        if q < 0 or wcost[q] == np.inf:
            return False
        if not _proven_step(wptr, widx, wdat, wexit, q, ok):
            left[n_left] = s
            n_left += 1
            if n_left > k // 8:  # far from a proof: the graph search is cheaper than more passes
                return False
        else:
            ok[s] = True
    for _ in range(_DESCENT_PASSES):
        if n_left == 0:
            return True
        still = 0
        for t in range(n_left):
            s = left[t]
            if _proven_step(wptr, widx, wdat, wexit, mu[s], ok):
                ok[s] = True
            else:
                left[still] = s
                still += 1
        if still == n_left:
            return False
        n_left = still
    return n_left == 0


@nb.njit(**_OPTS)
def _proven_step(wptr, widx, wdat, wexit, q, ok):
    """Whether row ``q`` exits or moves with positive probability to a state marked ``ok``."""
    if wexit[q]:
        return True
    for e in range(wptr[q], wptr[q + 1]):
        if wdat[e] > 0.0 and ok[widx[e]]:
            return True
    return False


@nb.njit(**_OPTS)
def policy_is_proper(wptr, widx, wdat, wcost, wexit, mu):
    """Whether every work state reaches the terminal set almost surely under ``mu`` (work rows).

    The policy stays in the live set, so it is proper iff every work state has a
    positive-probability path into the terminal set: backward search from the rows that enter it.
    """
    k = mu.size
    cnt = np.zeros(k + 1, dtype=np.int64)
    for s in range(k):
        q = mu[s]
        if q < 0 or wcost[q] == np.inf:
            return False
        for e in range(wptr[q], wptr[q + 1]):
            if wdat[e] > 0.0:
                cnt[widx[e] + 1] += 1
    for j in range(k):
        cnt[j + 1] += cnt[j]
    fill = cnt[:-1].copy()
    src = np.empty(cnt[k], dtype=np.int64)
    for s in range(k):
        q = mu[s]
        for e in range(wptr[q], wptr[q + 1]):
            if wdat[e] > 0.0:
                j = widx[e]
                src[fill[j]] = s
                fill[j] += 1
    seen = np.zeros(k, dtype=np.bool_)
    queue = np.empty(k, dtype=np.int64)
    n = 0
    for s in range(k):
        if wexit[mu[s]]:
            seen[s] = True
            queue[n] = s
            n += 1
    head = 0
    while head < n:
        j = queue[head]
        head += 1
        for e in range(cnt[j], cnt[j + 1]):
            s = src[e]
            if not seen[s]:
                seen[s] = True
                queue[n] = s
                n += 1
    return n == k


@nb.njit(**_OPTS)
def bound_checks(sptr, wptr, widx, wdat, wcost, L, U, mu):
    """``min_s ((T L)(s) - L(s))`` and ``max_s ((T_mu U)(s) - U(s))``: the bounds hold when >= 0 and <= 0."""
    low = np.inf
    up = -np.inf
    for s in range(L.size):
        best = np.inf
        for q in range(sptr[s], sptr[s + 1]):
            acc = wcost[q]
            acc2 = 0.0
            e = wptr[q]
            end = wptr[q + 1]
            while e + 1 < end:
                acc += wdat[e] * L[widx[e]]
                acc2 += wdat[e + 1] * L[widx[e + 1]]
                e += 2
            if e < end:
                acc += wdat[e] * L[widx[e]]
            acc += acc2
            if acc < best:
                best = acc
        if best - L[s] < low:
            low = best - L[s]
        acc = wcost[mu[s]]
        acc2 = 0.0
        e = wptr[mu[s]]
        end = wptr[mu[s] + 1]
        while e + 1 < end:
            acc += wdat[e] * U[widx[e]]
            acc2 += wdat[e + 1] * U[widx[e + 1]]
            e += 2
        if e < end:
            acc += wdat[e] * U[widx[e]]
        acc += acc2
        if acc - U[s] > up:
            up = acc - U[s]
    return low, up


@nb.njit(**_OPTS)
def q_and_residual(gptr, cptr, cidx, cdat, ccost, cact, terminal, m, J, Q, qmin, disc, tie_rtol, policy, tied):
    """``Q`` as ``q_from_J`` computes it (``inf`` at disabled actions), ``qmin = min_u Q``, the Bellman residual
    over the finite non-terminal states, and ``policy`` = the lowest-index action of each such state within
    ``tie_rtol * (1 + min Q)`` of the minimum (-1 elsewhere; see :func:`progress_policy` for the zero-cost
    rule); ``tied[q]`` says whether row ``q`` is within that band at such a state. A ``Q`` of no rows is
    not written (the caller computes it later, if asked, with ``q_from_J``: the same floats).

    Rows of the grouped matrix (:func:`compact_rows`). The same float operations as
    :func:`~models.solvers._core.q_from_J` on :func:`~models.solvers._core.masked_cost`: a
    deterministic model's ``J[successor]`` itself, else scipy's CSR matvec (a sum from 0 in row
    order), then ``* d``, then ``+ cost``; a disabled action (an empty row, not grouped) reads
    ``0 + inf``. Returns ``(residual, top, n_term)``: the largest finite ``qmin`` of a non-terminal
    state and the number of terminal states.
    """
    n = terminal.size
    nq = cptr.size - 1
    discounted = disc.size > 0
    ident = cact.size == 0
    store = Q.shape[0] > 0
    det = nq == n * m and cptr[nq] == nq  # every action enabled, one successor each: q_from_J's gather
    if det:
        for q in range(nq):
            if cptr[q + 1] - cptr[q] != 1:
                det = False
                break
    res = 0.0
    top = 0.0
    n_term = 0
    onep = 1.0 + tie_rtol
    vals = np.empty(max(m, 1))
    for i in range(n):
        policy[i] = -1
        for q in range(gptr[i], gptr[i + 1]):
            tied[q] = False
        if terminal[i]:
            if store:
                for u in range(m):
                    Q[i, u] = 0.0
            qmin[i] = 0.0
            n_term += 1
            continue
        if store and not ident:
            for u in range(m):
                Q[i, u] = np.inf
        q_i = np.inf
        for q in range(gptr[i], gptr[i + 1]):
            if det:
                v = J[cidx[cptr[q]]]
            else:
                v = 0.0
                for e in range(cptr[q], cptr[q + 1]):
                    v += cdat[e] * J[cidx[e]]
            if discounted:
                v *= disc[q]
            v += ccost[q]
            vals[q - gptr[i]] = v
            if store:
                Q[i, q - gptr[i] if ident else cact[q]] = v
            if v < q_i:
                q_i = v
        qmin[i] = q_i
        if np.isfinite(J[i]) and np.isfinite(q_i):
            d = abs(q_i - J[i])
            if d > res:
                res = d
            if q_i > top:
                top = q_i
            thr = q_i * onep
            thr += tie_rtol
            for q in range(gptr[i], gptr[i + 1]):
                if vals[q - gptr[i]] <= thr:
                    tied[q] = True
                    if policy[i] < 0:
                        policy[i] = q - gptr[i] if ident else cact[q]
        elif np.isfinite(J[i]):
            res = np.inf
    return res, top, n_term


@nb.njit(**_OPTS)
def cheap_rows(ccost, tol_max):
    """How many rows (enabled actions) cost at most ``tol_max`` (the tie rule's zero-cost test)."""
    c = 0
    for q in range(ccost.size):
        if ccost[q] <= tol_max:
            c += 1
    return c


@nb.njit(**_OPTS)
def progress_policy(gptr, cptr, cidx, cact, qstate, terminal, m, tied, rptr, rrow, policy, leave):
    """The zero-cost branch of the tie rule: per state the lowest-index tied action that moves with positive
    probability closer to the terminal set, in hops over tied rows (``tied``, :func:`q_and_residual`), else the
    lowest tied index (already in ``policy``). ``leave`` (rows, length 0 if none): rows that also enter the stop
    state of a discounted model (hop 0)."""
    n = terminal.size
    ident = cact.size == 0
    hop = np.full(n, n + 1, dtype=np.int64)  # unreached: n + 1, like inf
    queue = np.empty(n, dtype=np.int64)
    k = 0
    for i in range(n):
        if terminal[i]:
            hop[i] = 0
            queue[k] = i
            k += 1
    if leave.size:  # the stop state is at hop 0: its tied predecessors at hop 1
        for i in range(n):
            for q in range(gptr[i], gptr[i + 1]):
                if tied[q] and leave[q]:
                    hop[i] = 1
                    queue[k] = i
                    k += 1
                    break
    head = 0
    while head < k:
        j = queue[head]
        head += 1
        for e in range(rptr[j], rptr[j + 1]):
            q = rrow[e]
            if tied[q]:
                i = q // m if ident else qstate[q]
                if hop[i] == n + 1:
                    hop[i] = hop[j] + 1
                    queue[k] = i
                    k += 1
    for i in range(n):
        if policy[i] < 0:  # terminal, or no finite Q
            continue
        for q in range(gptr[i], gptr[i + 1]):
            if not tied[q]:
                continue
            progress = leave.size > 0 and leave[q]
            if not progress:
                for e in range(cptr[q], cptr[q + 1]):
                    if hop[cidx[e]] < hop[i]:
                        progress = True
                        break
            if progress:
                policy[i] = q - gptr[i] if ident else cact[q]
                break


@nb.njit(**_OPTS)
def deterministic_q_policy(indices, cost, J, terminal, m, tie_rtol):
    """``Q = cost + J[successor]`` (0 at terminal states) and the lowest-index action within the tie band of ``J``.

    The same float operations as ``q_from_J`` and ``greedy_policy_from_q`` with
    ``qmin = J`` (no zero-cost tie handling: the caller checks there is none).
    """
    n = J.size
    Q = np.empty((n, m))
    policy = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        if terminal[i]:
            for u in range(m):
                Q[i, u] = 0.0
            continue
        ji = J[i]
        fin = ji < np.inf
        thr = ji * (1.0 + tie_rtol)
        thr += tie_rtol
        p = -1
        for u in range(m):
            q = J[indices[i * m + u]]
            q += cost[i, u]
            Q[i, u] = q
            if p < 0 and fin and q <= thr:
                p = u
        policy[i] = p
    return Q, policy
