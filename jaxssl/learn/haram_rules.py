"""HARAM's two rules (match and learn, and scoring), and the cluster layer.

* ``rule='mlaram'`` follows scikit-multilearn(-ng) ``MLARAM`` exactly:
  complement coding, candidates restricted to nodes of the same label set
  (room), choice ``|Φ∧w|/(α+|w|)`` with α = ``choice_alpha`` (0) in training,
  strict ``|Φ∧w|/|Φ| > vigilance`` match test tried in activation order (ties:
  higher node index first, as MLARAM's reversed argsort with a stable sort),
  fast learning ``w ← Φ∧w``; node labels are counts. Scores: activations with
  α = ``predict_alpha``; nodes with ``(a_max − a)/a_max <= threshold·(a_max − a_min)``
  are kept and their label (count) vectors averaged, weighted by activation.
* ``rule='thesis'`` follows the thesis's equations 3.1–3.4: activation
  ``T = γ|Φ∧w^φ|/(α_φ+|w^φ|) + (1−γ)|R∧w^r|/(α_r+|w^r|)`` over all nodes,
  match ``|Φ∧w^φ|/|Φ| >= ρ_φ`` and ``|R∧w^r|/|R| >= ρ_r`` in activation order
  (ties: lower index first), update ``w ← λ(I∧w) + (1−λ)w``; a new node is a
  unity node updated once by eq. 3.4. Scores: room r gets the best ``T_k`` of
  the nodes committed with room r, with ``R`` = room r's complement-coded
  one-hot (0 when room r has no active node).

The cluster layer (Benites & Sapozhnikova 2015) is a Fuzzy ART over the node
prototypes: a committed node is presented to it (choice ``|w∧C|/(α+|C|)``, match
``|w∧C|/|w| >= cluster_vigilance``, first passing cluster in choice order, ties
lower index; else a new cluster ``C = w``; resonance ``C ← C∧w``); when a node's
prototype shrinks its cluster's prototype shrinks with it, so a cluster box always
contains its members. At scoring time only members of the ``top_clusters``
clusters with the highest choice value for the input are activated.

Every function takes the :class:`~jaxssl.learn.haram_state.HaramConfig` first and
works on one state; the optional ``num`` / ``cnum`` (node / cluster overlaps of
the input) and ``fc`` (its code) let the fused step share one pass between
scoring and updating.

References: scikit-multilearn-ng 0.0.8 ``skmultilearn/adapt/mlaram.py``; Z. Zhang,
"Sound Source Localization in Complex Indoor Environment: A Self-Supervised
Incremental Learning Approach", M.S. thesis, UCLA, 2019, eqs. 3.1–3.4; Benites &
Sapozhnikova, "HARAM: a hierarchical ARAM neural network for large-scale text
classification", ICDMW, 2015.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .haram_coding import code_of, last_argmax, room_code, row_sum, shrink
from .haram_kernels import overlap_prefix, put, set_row
from .haram_state import HaramConfig, HaramState

__all__ = ["mlaram_match", "thesis_match", "update", "cluster_update", "active_nodes",
           "mlaram_scores", "thesis_scores", "scores"]


def mlaram_match(cfg: HaramConfig, state: HaramState, num, fcs, same, rc):
    """MLARAM's match: only same-room nodes compete (others have activation 0).

    Returns:
      ``(passing [cap] bool, winner, best same-room node)``.
    """
    dt = state.wr.dtype
    act = jnp.where(same, num / (cfg.choice_alpha * cfg.scale + state.w_sum.astype(dt)), 0)
    passing = same & (num / fcs > cfg.vigilance) & (jnp.max(act) != 0)
    win = last_argmax(jnp.where(passing, act, -jnp.inf))
    best_same = last_argmax(jnp.where(same, act, -jnp.inf))
    return passing, win, best_same


def thesis_match(cfg: HaramConfig, state: HaramState, num, fcs, same, rc):
    """The thesis's match (eqs. 3.1–3.3) over all valid nodes, ties lower index first.

    Returns:
      ``(passing [cap] bool, winner, best same-room node)``.
    """
    dt = state.wr.dtype
    n_rooms = state.wr.shape[1] // 2
    valid = jnp.arange(state.w.shape[0]) < state.n
    lab = jnp.minimum(state.wr, rc).sum(-1)
    act = (cfg.gamma * num / (cfg.alpha_phi * cfg.scale + state.w_sum.astype(dt))
           + (1 - cfg.gamma) * lab / (cfg.alpha_r + state.wr.sum(-1)))
    passing = valid & (num / fcs >= cfg.rho_phi) & (lab / n_rooms >= cfg.rho_r)
    win = jnp.argmax(jnp.where(passing, act, -jnp.inf))
    best_same = jnp.argmax(jnp.where(same, act, -jnp.inf))
    return passing, win, best_same


def update(cfg: HaramConfig, state: HaramState, x, room, num=None, cnum=None, i=None, fc=None):
    """Present ``x [D]`` with label ``room``: resonance with a node or a new node.

    A sample that needs a new node when all slots are taken increments
    ``state.overflow`` and updates the best same-room node instead (no write when
    the room has no node). ``i``: the sample index (recorded in ``src`` / ``rep``).
    """
    dt = state.wr.dtype
    cap = state.w.shape[0]
    n_rooms = state.wr.shape[1] // 2
    room = jnp.asarray(room, jnp.int32)
    fc, fcs = code_of(x, dt, fc, cfg.quantized)
    if num is None:
        num, w = overlap_prefix(state.w, fc, state.n, dt, cfg.quantized)
        state = state._replace(w=w)
    valid = jnp.arange(cap) < state.n
    same = valid & (state.room == room)
    rc = room_code(room, n_rooms, dt)
    match = mlaram_match if cfg.rule == "mlaram" else thesis_match
    passing, win, best_same = match(cfg, state, num, fcs, same, rc)
    found = passing.any()
    full = state.n >= cap
    commit = ~found & ~full
    over = ~found & full
    modify = found | (over & same.any())
    write = commit | modify
    j = jnp.where(found, win, jnp.where(commit, jnp.minimum(state.n, cap - 1), best_same))

    old = state.w[j]
    unity = jnp.full_like(fc, cfg.one)
    row = jnp.where(commit, shrink(unity, fc, cfg.lam), shrink(old, fc, cfg.lam))
    row = jnp.where(write, row, old)
    if cfg.quantized and cfg.fast:
        # |fc ∧ w_j| is num[j] (exact integers); a new node is fc itself
        row_sum_j = jnp.where(commit, fcs, jnp.where(modify, num[j], state.w_sum[j]))
        row_sum_j = row_sum_j.astype(jnp.int32)
    else:
        row_sum_j = row_sum(row, cfg.quantized)
    old_r = state.wr[j]
    lam_r = cfg.lam_r
    if lam_r == 1.0:
        rrow = jnp.where(commit, rc, jnp.minimum(old_r, rc))
    else:
        rrow = jnp.where(commit, lam_r * rc + (1 - lam_r),
                         lam_r * jnp.minimum(old_r, rc) + (1 - lam_r) * old_r)
    rrow = jnp.where(write, rrow, old_r)
    new = state._replace(
        w=set_row(state.w, j, row),
        w_sum=put(state.w_sum, j, jnp.where(write, row_sum_j, state.w_sum[j])),
        wr=put(state.wr, j, rrow),
        room=put(state.room, j, jnp.where(commit, room, state.room[j])),
        count=put(state.count, j, state.count[j] + write.astype(jnp.int32)),
        src=put(state.src, j, jnp.where(
            write, jnp.where(commit, -1 if i is None else i, -1), state.src[j])),
        rep=put(state.rep, j, jnp.where(commit, -1 if i is None else i, state.rep[j])),
        n=state.n + commit.astype(jnp.int32),
        overflow=state.overflow + over.astype(jnp.int32),
    )
    if not cfg.hierarchical:
        return new
    return cluster_update(cfg, new, j, row, row_sum_j, commit, modify, cnum)


def cluster_update(cfg: HaramConfig, state: HaramState, j, p, p_sum, commit, modify,
                   cnum=None):
    """Present node ``j``'s new prototype ``p`` (``|p| = p_sum``) to the cluster layer.

    A new node joins the first passing cluster (choice order) or opens one; a full
    layer increments ``cluster_overflow`` and puts it in its best cluster. ``cnum``:
    ``|x ∧ C|`` from the scoring pass (a new node is ``p = x`` under fast learning).
    """
    dt = state.wr.dtype
    ccap = state.cw.shape[0]
    if cnum is None:
        cnum, cw = overlap_prefix(state.cw, p, state.n_clusters, dt, cfg.quantized)
        state = state._replace(cw=cw)
    cvalid = jnp.arange(ccap) < state.n_clusters
    cluster_alpha = cfg.predict_alpha * cfg.scale
    choice = jnp.where(cvalid, cnum / (cluster_alpha + state.cw_sum.astype(dt)), -jnp.inf)
    passing = cvalid & (cnum / p_sum.astype(dt) >= cfg.cluster_vigilance)
    c_found = passing.any()
    c_full = state.n_clusters >= ccap
    c_new = commit & ~c_found & ~c_full
    c_over = commit & ~c_found & c_full
    c_art = jnp.where(c_found, jnp.argmax(jnp.where(passing, choice, -jnp.inf)),
                      jnp.where(c_full, jnp.argmax(choice), state.n_clusters))
    c_art = jnp.minimum(c_art, ccap - 1)
    c = jnp.where(commit, c_art, jnp.maximum(state.cluster[j], 0)).astype(jnp.int32)
    touch = commit | modify
    old = state.cw[c]
    crow = jnp.where(c_new, p, jnp.minimum(old, p))
    crow = jnp.where(touch, crow, old)
    if cfg.quantized and cfg.fast:
        # C <= every member's prototype, so C ∧ p = C ∧ x for a member's update
        # and a new node is p = x: |crow| is cnum[c] (exact integers)
        crow_sum = jnp.where(c_new, p_sum, cnum[c].astype(jnp.int32))
    else:
        crow_sum = row_sum(crow, cfg.quantized)
    return state._replace(
        cw=set_row(state.cw, c, crow),
        cw_sum=put(state.cw_sum, c, jnp.where(touch, crow_sum, state.cw_sum[c])),
        cluster=put(state.cluster, j, jnp.where(commit, c, state.cluster[j])),
        crep=put(state.crep, c, jnp.where(c_new, state.rep[j], state.crep[c])),
        n_clusters=state.n_clusters + c_new.astype(jnp.int32),
        cluster_overflow=state.cluster_overflow + c_over.astype(jnp.int32),
    )


def active_nodes(cfg: HaramConfig, state: HaramState, fc, cnum=None):
    """``[cap]`` bool: the valid nodes, restricted (hierarchical) to members of the
    ``top_clusters`` clusters of highest choice for the coded input ``fc``."""
    dt = state.wr.dtype
    cap = state.w.shape[0]
    valid = jnp.arange(cap) < state.n
    if not cfg.hierarchical:
        return valid
    ccap = state.cw.shape[0]
    if cnum is None:
        cnum, _ = overlap_prefix(state.cw, fc, state.n_clusters, dt, cfg.quantized)
    cvalid = jnp.arange(ccap) < state.n_clusters
    cluster_alpha = cfg.predict_alpha * cfg.scale
    choice = jnp.where(cvalid, cnum / (cluster_alpha + state.cw_sum.astype(dt)), -jnp.inf)
    k = min(cfg.top_clusters, ccap)
    _, top = jax.lax.top_k(choice, k)
    chosen = jnp.zeros((ccap,), bool).at[top].set(cvalid[top])
    return valid & chosen[jnp.maximum(state.cluster, 0)]


def mlaram_scores(cfg: HaramConfig, state: HaramState, num, active):
    """MLARAM's prediction: the activation-weighted mean label (count) vector of the
    nodes within the threshold band, ``[n_rooms]`` (0 without any)."""
    dt = state.wr.dtype
    n_rooms = state.wr.shape[1] // 2
    any_active = active.any()
    a = num / (cfg.predict_alpha * cfg.scale + state.w_sum.astype(dt))
    a_max = jnp.max(jnp.where(active, a, -jnp.inf))
    a_min = jnp.min(jnp.where(active, a, jnp.inf))
    a_max_safe = jnp.where(any_active & (a_max > 0), a_max, 1)
    # MLARAM keeps the sorted prefix until (a_w - a_i)/a_w > t·(a_w - a_min);
    # that quantity is monotone along the sort, so the prefix is this set.
    sel = active & ~((a_max_safe - a) / a_max_safe > cfg.threshold * (a_max - a_min))
    wgt = jnp.where(sel, a, 0)
    oh = jax.nn.one_hot(state.room, n_rooms, dtype=dt)
    total = wgt.sum()
    s = (wgt * state.count.astype(dt)) @ oh / jnp.where(total > 0, total, 1)
    return jnp.where(any_active & (total > 0), s, jnp.zeros_like(s))


def thesis_scores(cfg: HaramConfig, state: HaramState, num, active):
    """The thesis's scores: room r gets the best ``T_k`` (eq. 3.1, ``R`` = room r's
    code) among the active nodes of room r, ``[n_rooms]`` (0 without any)."""
    dt = state.wr.dtype
    n_rooms = state.wr.shape[1] // 2
    rooms_code = room_code(jnp.arange(n_rooms), n_rooms, dt)  # [R, 2R]
    lab = jnp.minimum(state.wr[:, None, :], rooms_code[None]).sum(-1)  # [cap, R]
    t = (cfg.gamma * (num / (cfg.alpha_phi * cfg.scale + state.w_sum.astype(dt)))[:, None]
         + (1 - cfg.gamma) * lab / (cfg.alpha_r + state.wr.sum(-1))[:, None])
    own = active[:, None] & (state.room[:, None] == jnp.arange(n_rooms)[None])
    best = jnp.max(jnp.where(own, t, -jnp.inf), axis=0)
    return jnp.where(own.any(0), best, jnp.zeros_like(best))


def scores(cfg: HaramConfig, state: HaramState, x, num=None, cnum=None, fc=None):
    """Room scores ``[n_rooms]`` for ``x [D]`` (finite; all 0 before the first update)."""
    dt = state.wr.dtype
    fc, _ = code_of(x, dt, fc, cfg.quantized)
    if num is None:
        num, _ = overlap_prefix(state.w, fc, state.n, dt, cfg.quantized)
    active = active_nodes(cfg, state, fc, cnum)
    rule = mlaram_scores if cfg.rule == "mlaram" else thesis_scores
    return rule(cfg, state, num, active)
