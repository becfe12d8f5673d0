"""HARAM's fused scores-then-update step for the runners, and its per-sample-set table.

:func:`step` shares one overlap pass over the filled nodes (and clusters) between
scoring and updating. In quantized mode with fast learning the runners also build
a pairwise overlap table of the sample set once per batch of orderings
(:func:`prepare`, through :func:`jaxssl.learn.table_for`); with it, nodes that are
still a copy of one input read their overlap from the table, and under the MLARAM
rule :func:`bounded_step` computes exact overlaps only for the nodes whose bounds
leave match tracking, the extreme activations or the threshold selection open
(typically 2-3 of ~40 nodes). Results equal ``scores`` then ``update`` bit for bit
(quantized; float prototypes to rounding of the shared pass).

References: Carpenter, Grossberg & Rosen, "Fuzzy ART", Neural Networks, 1991
(boxes: a category's box contains every input it coded).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .haram_coding import code, code_of, overlap
from .haram_kernels import any_batch, overlap_prefix, overlap_rows
from .haram_rules import active_nodes, scores, update
from .haram_state import HaramConfig, HaramState

__all__ = ["prepare", "step", "bounded_step"]

_TABLE_MAX = 4096  # largest sample set for the runners' pairwise overlap table
_BOUNDED = True  # with the table: exact overlaps only where bounds leave outputs open


def prepare(cfg: HaramConfig, X):
    """Per-sample-set table: ``P[s, u] = |fc(X_s) ∧ fc(X_u)|`` ``[n, n]`` (the overlap of
    any input with a node that is still a copy of input ``u``; exact integers in
    quantized mode) and the codes ``[n, 2·dim]`` of the inputs; None unless quantized
    with fast learning and ``n <= _TABLE_MAX``."""
    if not (cfg.quantized and cfg.fast) or X.shape[0] > _TABLE_MAX:
        return None
    dt = jnp.asarray(0.0).dtype
    codes = jax.vmap(lambda x: code(x, dt, True)[0])(X)
    return jax.lax.map(lambda c: overlap(codes, c, dt, True), codes), codes


def step(cfg: HaramConfig, state: HaramState, x, room, i=None, table=None):
    """``(update(state, x, room), scores(state, x))`` sharing one pass over the nodes.

    With the sample index ``i`` and :func:`prepare`'s ``table``, nodes that are still
    copies of an input take their overlap from the table and row blocks made only
    of such nodes are skipped.
    """
    if table is not None and cfg.rule == "mlaram" and cfg.fast and _BOUNDED:
        return bounded_step(cfg, state, x, jnp.asarray(room, jnp.int32), i, table)
    dt = state.wr.dtype
    q = cfg.quantized
    if table is None:
        fc = code(x, dt, q)[0]
        num, w = overlap_prefix(state.w, fc, state.n, dt, q)
    else:
        single = state.src >= 0
        fc = table[1][i]
        looked = table[0][i][jnp.maximum(state.src, 0)]
        num, w = overlap_prefix(state.w, fc, state.n, dt, q, need=~single)
        num = jnp.where(single, looked, num)
    state = state._replace(w=w)
    cnum = None
    if cfg.hierarchical:
        cnum, cw = overlap_prefix(state.cw, fc, state.n_clusters, dt, q)
        state = state._replace(cw=cw)
    s = scores(cfg, state, x, num, cnum, fc)
    return update(cfg, state, x, room, num, cnum if cfg.fast else None,
                  None if table is None else i, fc), s


def bounded_step(cfg: HaramConfig, state: HaramState, x, room, i, table):
    """:func:`step` (MLARAM rule, with the table) computing exact overlaps only for the
    nodes (and clusters) that can change its outputs.

    Every node's box contains the input that committed it (``w <= fc(X_rep)``), so
    with ``P = table[i][rep]`` and the box width ``wid = |fc| - |w|``:
    ``P - wid <= |fc ∧ w| <= min(|w|, P)`` (exact for a node that is still a copy of
    one input, ``wid = 0``). The outputs depend on the node overlaps only through:
    the vigilance test and choice of same-room nodes (match tracking), and the
    largest and smallest activation of the active nodes and the activations of the
    threshold-selected ones (scores). Exact overlaps are computed for every node
    whose bounds do not settle these (the same float expressions on the bounds:
    they are monotone in the overlap); the others take their upper bound, which
    changes none of the outputs. Clusters are all computed exactly (those still
    equal to one input from the table). Results equal :func:`step` bit for bit.
    """
    dt = state.wr.dtype
    q = cfg.quantized
    cap = state.w.shape[0]
    fc, fcs = code_of(x, dt, table[1][i], q)
    pi = table[0][i]
    valid = jnp.arange(cap) < state.n
    ws = state.w_sum.astype(dt)
    known = state.rep >= 0
    pk = pi[jnp.maximum(state.rep, 0)]
    hi = jnp.where(known, jnp.minimum(ws, pk), ws)
    lo = jnp.where(known, jnp.maximum(pk - (fcs - ws), 0), 0)

    cnum = None
    if cfg.hierarchical:
        # all clusters (the top clusters need nearly all of them: their boxes are
        # wide, so their bounds are loose), except those still equal to one
        # input's code (|C| = |fc|, C <= fc(X_crep)), read from the table
        cexact = (state.crep >= 0) & (state.cw_sum.astype(dt) == fcs)
        cex, cw = overlap_prefix(state.cw, fc, state.n_clusters, dt, q, need=~cexact)
        state = state._replace(cw=cw)
        cnum = jnp.where(cexact, pi[jnp.maximum(state.crep, 0)], cex)
    active = active_nodes(cfg, state, fc, cnum)

    same = valid & (state.room == room)
    choice_alpha_u, predict_alpha_u = cfg.choice_alpha * cfg.scale, cfg.predict_alpha * cfg.scale

    def act(v):
        return jnp.where(same, v / (choice_alpha_u + ws), 0)

    def a_of(v):
        return v / (predict_alpha_u + ws)

    need = same & (hi / fcs > cfg.vigilance)  # may pass the vigilance test
    need |= same & (act(hi) >= jnp.max(act(lo)))  # may be the best same-room node
    need |= active & (a_of(hi) >= jnp.max(jnp.where(active, a_of(lo), -jnp.inf)))
    exact = lo >= hi  # bounds that meet are exact (a node still a copy of its input)
    need &= ~exact
    ex, w = overlap_rows(state.w, fc, need, dt, q)
    num, lo = jnp.where(need, ex, hi), jnp.where(need, ex, lo)
    # a_max is now exact; a_min lies in [amin_lo, amin_hi], the band in [b_lo, b_hi]
    a_max = jnp.max(jnp.where(active, a_of(num), -jnp.inf))
    a_max_safe = jnp.where(active.any() & (a_max > 0), a_max, 1)

    def band(num, lo):
        amin_lo = jnp.min(jnp.where(active, a_of(lo), jnp.inf))
        amin_hi = jnp.min(jnp.where(active, a_of(num), jnp.inf))
        return cfg.threshold * (a_max - amin_hi), cfg.threshold * (a_max - amin_lo), amin_hi

    def gap(v):
        return (a_max_safe - a_of(v)) / a_max_safe

    def unsettled(num, lo, done):
        """Computed nodes whose selection depends on where a_min lies."""
        b_lo, b_hi, _ = band(num, lo)
        g = gap(num)
        return (active & done & ((g > b_lo) != (g > b_hi))).any()

    # nodes that the bounds do not rule out of the selection
    need2 = active & ~need & ~exact & ~(gap(num) > band(num, lo)[1])

    def more(w, num, lo):
        ex2, w = overlap_rows(w, fc, need2, dt, q)
        num, lo = jnp.where(need2, ex2, num), jnp.where(need2, ex2, lo)
        done = need | need2 | exact
        # a computed node whose selection depends on a_min: make a_min exact
        need3 = (unsettled(num, lo, done) & active & ~done
                 & (a_of(lo) <= band(num, lo)[2]))
        ex3, w = overlap_rows(w, fc, need3, dt, q)
        return w, jnp.where(need3, ex3, num)

    # usually settled after the first pass: skip the rest for the whole group
    rest = any_batch(need2.any() | unsettled(num, lo, need | exact))
    w, num = jax.lax.cond(rest, more, lambda w, num, lo: (w, num), w, num, lo)
    state = state._replace(w=w)

    s = scores(cfg, state, x, num, cnum, fc)
    return update(cfg, state, x, room, num, cnum, i, fc), s
