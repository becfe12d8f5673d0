"""HARAM: fuzzy ARAM with an optional hierarchical (cluster) layer, as a Learner.

Two rules share one fixed-capacity state:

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

The hierarchical layer (Benites & Sapozhnikova 2015) is a Fuzzy ART over the
node prototypes: a committed node is presented to it (choice
``|w∧C|/(predict_alpha+|C|)``, match ``|w∧C|/|w| >= cluster_vigilance``, first
passing cluster in choice order, ties lower index; else a new cluster ``C = w``;
resonance ``C ← C∧w``); when a node's prototype shrinks its cluster's
prototype shrinks with it (``C ← C∧w``), so a cluster box always contains its
members. At scoring time only members of the ``top_clusters`` clusters with the
highest choice value for the input are activated.

Speed (the runners' fused step, same results): the overlap pass covers only the
filled node rows, in blocks, and under ``vmap`` a custom batching rule runs it to
the group's largest fill with contiguous slices; row writes under ``vmap`` are
per-example in-place updates. In quantized mode the runners build a pairwise
overlap table of the sample set once per batch of orderings
(:func:`jaxssl.learn._api.batch_table`); with it (MLARAM rule) every node's
overlap is bounded by the table entry of the input that committed it (which stays
inside the node's box) and the box width, and exact overlaps are computed only for
the nodes whose bounds leave match tracking, the extreme activations or the
threshold selection open (typically 2-3 of ~40 nodes; gathered across the
vmapped group), cluster overlaps in one pass over the filled clusters, those
still equal to one input read from the table (``bounded_step``).

Capacity is fixed. A sample that needs a new node when all ``capacity`` nodes
are taken increments ``state.overflow`` and updates the best same-room node
instead (no write when the room has no node). A full cluster layer increments
``state.cluster_overflow`` and puts the node in its best cluster.

References: Tan, "Adaptive Resonance Associative Map", Neural Networks 1995;
Benites & Sapozhnikova, "HARAM: a hierarchical ARAM neural network for
large-scale text classification", ICDMW 2015; scikit-multilearn-ng 0.0.8
``skmultilearn/adapt/mlaram.py``; Carpenter, Grossberg & Rosen, "Fuzzy ART",
Neural Networks 1991; thesis seeds/000 eqs. 3.1–3.4.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxssl._checks import check_choice, check_int, check_positive

from ._api import Learner, register_step

__all__ = ["HaramState", "haram"]

_BLOCK = 16  # node rows per block of the prefix loop
_TABLE_MAX = 4096  # largest sample set for the runners' pairwise overlap table
_BOUNDED = True  # with the table: exact overlaps only where bounds leave outputs open
_THESIS_KEYS = ("gamma", "alpha_phi", "alpha_r", "rho_phi", "rho_r", "lambda_phi", "lambda_r")


class HaramState(NamedTuple):
    """Fixed-capacity HARAM state (stackable over orderings).

    Attributes:
      w: ``[capacity, 2·dim]`` complement-coded node prototypes ``(a, 1−b)``;
        float, or uint8 in units of 1/255 when ``quantized``. Empty slots are 1.
      w_sum: ``[capacity]`` ``|w_k|`` (float; int32 in units of 1/255 when quantized).
      wr: ``[capacity, 2·n_rooms]`` complement-coded label-side weights.
      room: ``[capacity]`` int32 room of each node (the room it was committed
        with), ``-1`` for an empty slot.
      count: ``[capacity]`` int32 samples absorbed by each node (MLARAM's label
        counts).
      n: int32 number of committed nodes (the filled prefix).
      overflow: int32 number of samples that found all nodes taken.
      cluster: ``[capacity]`` int32 cluster of each node, ``-1`` if none.
      cw: ``[cluster_capacity, 2·dim]`` cluster prototypes (one unused row when
        the hierarchical layer is off).
      cw_sum: ``[cluster_capacity]`` ``|C_j|``.
      n_clusters: int32 number of clusters.
      cluster_overflow: int32 nodes that found all clusters taken.
      src: ``[capacity]`` int32: for a node that is still a copy of one input
        (committed, never modified), that input's sample index when the runner
        knows it (``run_ordering`` / episodes), else ``-1``. Lets the runners
        look such nodes' overlaps up in a per-bank table (quantized mode).
      rep: ``[capacity]`` int32: the sample index of the input that committed
        the node (it stays inside the node's box: ``w <= fc(X_rep)``), when the
        runner knows it, else ``-1``; bounds the node's overlap via the table.
      crep: ``[cluster_capacity]`` int32: a sample inside each cluster's box
        (the rep of the node that opened it), else ``-1``.
    """

    w: jax.Array
    w_sum: jax.Array
    wr: jax.Array
    room: jax.Array
    count: jax.Array
    n: jax.Array
    overflow: jax.Array
    cluster: jax.Array
    cw: jax.Array
    cw_sum: jax.Array
    n_clusters: jax.Array
    cluster_overflow: jax.Array
    src: jax.Array
    rep: jax.Array
    crep: jax.Array

    @property
    def capacity(self) -> int:
        return self.w.shape[-2]

    @property
    def overflowed(self) -> jax.Array:
        """Bool: some sample found the node store full."""
        return self.overflow > 0

    @property
    def labels(self) -> jax.Array:
        """``[..., capacity, n_rooms]`` MLARAM-style label vectors (count · one-hot)."""
        n_rooms = self.wr.shape[-1] // 2
        return self.count[..., None] * jax.nn.one_hot(self.room, n_rooms, dtype=jnp.int32)

    def narrow(self, size: int) -> HaramState:
        """The state restricted to its first ``size`` node (and cluster) slots."""
        cs = min(size, self.cw.shape[-2])
        return self._replace(
            w=self.w[:size], w_sum=self.w_sum[:size], wr=self.wr[:size],
            room=self.room[:size], count=self.count[:size], cluster=self.cluster[:size],
            src=self.src[:size], rep=self.rep[:size],
            cw=self.cw[:cs], cw_sum=self.cw_sum[:cs], crep=self.crep[:cs],
        )

    def widen(self, sub: HaramState) -> HaramState:
        """Write a :meth:`narrow` ed state back into this full-capacity one."""
        size, cs = sub.w.shape[0], sub.cw.shape[0]
        return sub._replace(
            w=self.w.at[:size].set(sub.w), w_sum=self.w_sum.at[:size].set(sub.w_sum),
            wr=self.wr.at[:size].set(sub.wr), room=self.room.at[:size].set(sub.room),
            count=self.count.at[:size].set(sub.count),
            cluster=self.cluster.at[:size].set(sub.cluster),
            src=self.src.at[:size].set(sub.src), rep=self.rep.at[:size].set(sub.rep),
            cw=self.cw.at[:cs].set(sub.cw), cw_sum=self.cw_sum.at[:cs].set(sub.cw_sum),
            crep=self.crep.at[:cs].set(sub.crep),
        )


@jax.custom_batching.custom_vmap
def _set_row(m, i, row):
    """``m.at[i].set(row)`` as a dynamic-update-slice, in place on CPU.

    Under ``vmap`` (a different row per example) XLA would turn it into a scatter
    that rewrites the whole batched matrix every step; the batching rule instead
    writes one row per example with a loop of in-place dynamic-update-slices.
    """
    return jax.lax.dynamic_update_slice_in_dim(m, row[None].astype(m.dtype), i, axis=0)


@_set_row.def_vmap
def _set_row_rule(axis_size, in_batched, m, i, row):
    m_b, i_b, row_b = in_batched
    if not m_b:
        m = jnp.broadcast_to(m, (axis_size,) + m.shape)
    i = i if i_b else jnp.broadcast_to(i, (axis_size,))
    row = row if row_b else jnp.broadcast_to(row, (axis_size,) + row.shape)
    zero = jnp.zeros((), jnp.int32)

    def body(b, m):
        r = jax.lax.dynamic_index_in_dim(row, b, 0, keepdims=True)[:, None].astype(m.dtype)
        return jax.lax.dynamic_update_slice(m, r, (jnp.asarray(b, jnp.int32),
                                                   jnp.asarray(i[b], jnp.int32), zero))

    return jax.lax.fori_loop(0, axis_size, body, m), True


def _put(a, j, v):
    """``a.at[j].set(v)`` for a small per-node array ``a [rows, ...]``, as a select:
    under ``vmap`` one elementwise op that fuses with its neighbours, where a
    scatter is a separate loop (the per-step overhead of the scan body)."""
    hit = (jnp.arange(a.shape[0]) == j).reshape((a.shape[0],) + (1,) * (a.ndim - 1))
    return jnp.where(hit, jnp.asarray(v, a.dtype), a)


@jax.custom_batching.custom_vmap
def _any_batch(pred):
    """``pred`` (a bool scalar); under ``vmap`` the OR over the batch, unbatched, so a
    ``lax.cond`` on it stays a real branch (skipped when no example needs it)."""
    return pred


@_any_batch.def_vmap
def _any_batch_rule(axis_size, in_batched, pred):
    return (jnp.any(pred) if in_batched[0] else pred), False


def _last_argmax(v):
    """Index of the maximum, ties broken towards the highest index."""
    return v.shape[0] - 1 - jnp.argmax(v[::-1])


def haram(
    *,
    vigilance=0.965,
    threshold=0.02,
    capacity=256,
    learning_rate=1.0,
    choice_alpha=0.0,
    predict_alpha=1e-13,
    hierarchical=True,
    cluster_vigilance=0.7,
    top_clusters=3,
    rule="mlaram",
    quantized=False,
    cluster_capacity=None,
    **thesis_kwargs,
) -> Learner:
    """Build a HARAM learner (see the module docstring for both rules).

    Args:
      vigilance: match threshold ρ on the input side, in [0, 1].
      threshold: MLARAM prediction threshold (relative activation band), >= 0.
      capacity: maximum number of nodes (static).
      learning_rate: λ of eq. 3.4 (1 = fast learning, as MLARAM), in (0, 1].
      choice_alpha: α of the choice function during training (MLARAM: 0).
      predict_alpha: α at scoring time (MLARAM: 1e-13); also the cluster layer's α.
      hierarchical: add the cluster layer (scores use the ``top_clusters`` best
        clusters only).
      cluster_vigilance: the cluster layer's Fuzzy ART vigilance.
      top_clusters: clusters activated at scoring time.
      rule: ``'mlaram'`` or ``'thesis'``.
      quantized: store prototypes as uint8 (value·255). Exact when inputs are
        multiples of 1/255 (uint8 inputs are taken as value·255; float inputs
        are rounded to the nearest multiple); needs fast learning (λ = 1).
        4–8× less memory traffic per step.
      cluster_capacity: maximum number of clusters (default ``capacity``).
      **thesis_kwargs: for ``rule='thesis'`` only: ``gamma`` (1.0),
        ``alpha_phi`` / ``alpha_r`` (``predict_alpha``), ``rho_phi``
        (``vigilance``), ``rho_r`` (1.0: same room only), ``lambda_phi`` /
        ``lambda_r`` (``learning_rate``).

    Returns:
      A :class:`~jaxssl.learn.Learner` whose state is a :class:`HaramState`.
      ``scores`` returns ``[n_rooms]`` finite values (0 for rooms without
      selected nodes, all 0 before the first update).

    References: Tan 1995; Benites & Sapozhnikova 2015; scikit-multilearn-ng
    ``MLARAM``; thesis seeds/000 eqs. 3.1–3.4.
    """
    # Equal settings give the same Learner object, so jitted runners that take
    # the learner as a static argument compile once per configuration.
    try:
        return _haram(vigilance, threshold, capacity, learning_rate, choice_alpha,
                      predict_alpha, hierarchical, cluster_vigilance, top_clusters, rule,
                      quantized, cluster_capacity, tuple(sorted(thesis_kwargs.items())))
    except TypeError as e:  # unhashable argument
        raise ValueError(f"haram: arguments must be Python scalars ({e})") from None


@functools.lru_cache(maxsize=256)
def _haram(vigilance, threshold, capacity, learning_rate, choice_alpha, predict_alpha,
           hierarchical, cluster_vigilance, top_clusters, rule, quantized, cluster_capacity,
           thesis_items) -> Learner:
    thesis_kwargs = dict(thesis_items)
    rule = check_choice("rule", rule, ("mlaram", "thesis"))
    vigilance = _unit("vigilance", vigilance)
    threshold = float(check_positive("threshold", threshold, allow_zero=True))
    capacity = check_int("capacity", capacity, min_value=1)
    learning_rate = _unit("learning_rate", learning_rate)
    if learning_rate == 0:
        raise ValueError("learning_rate: expected a value in (0, 1], got 0")
    choice_alpha = float(check_positive("choice_alpha", choice_alpha, allow_zero=True))
    predict_alpha = float(check_positive("predict_alpha", predict_alpha, allow_zero=True))
    hierarchical = bool(hierarchical)
    cluster_vigilance = _unit("cluster_vigilance", cluster_vigilance)
    top_clusters = check_int("top_clusters", top_clusters, min_value=1)
    quantized = bool(quantized)
    if cluster_capacity is None:
        cluster_capacity = capacity
    cluster_capacity = check_int("cluster_capacity", cluster_capacity, min_value=1)
    if not hierarchical:
        cluster_capacity = 1  # unused; one row keeps every state leaf non-empty
    unknown = sorted(set(thesis_kwargs) - set(_THESIS_KEYS))
    if unknown:
        raise ValueError(f"haram: unknown keyword(s) {unknown}; thesis keywords are {_THESIS_KEYS}")
    if rule == "mlaram" and thesis_kwargs:
        raise ValueError(f"{sorted(thesis_kwargs)}: only valid with rule='thesis'")
    gamma = _unit("gamma", thesis_kwargs.get("gamma", 1.0))
    alpha_phi = float(check_positive("alpha_phi", thesis_kwargs.get("alpha_phi", predict_alpha),
                                     allow_zero=True))
    alpha_r = float(check_positive("alpha_r", thesis_kwargs.get("alpha_r", predict_alpha),
                                   allow_zero=True))
    rho_phi = _unit("rho_phi", thesis_kwargs.get("rho_phi", vigilance))
    rho_r = _unit("rho_r", thesis_kwargs.get("rho_r", 1.0))
    lam = learning_rate if rule == "mlaram" else _unit(
        "lambda_phi", thesis_kwargs.get("lambda_phi", learning_rate))
    lam_r = 1.0 if rule == "mlaram" else _unit(
        "lambda_r", thesis_kwargs.get("lambda_r", learning_rate))
    if lam == 0 or lam_r == 0:
        raise ValueError("lambda_phi/lambda_r: expected values in (0, 1], got 0")
    if quantized and lam != 1.0:
        raise ValueError("quantized: needs fast learning (learning_rate / lambda_phi = 1)")

    one = 255 if quantized else 1.0
    scale = 255.0 if quantized else 1.0  # α in the overlap's units (1/255 when quantized)
    choice_alpha_u, predict_alpha_u = choice_alpha * scale, predict_alpha * scale
    alpha_phi_u, cluster_alpha = alpha_phi * scale, predict_alpha * scale

    def fdtype():
        return jnp.asarray(0.0).dtype  # float32, or float64 under jax_enable_x64

    def code(x, dt):
        """Complement-code ``x``: ``(fc [2D], |fc|)``; ``|fc|`` in the overlap's units."""
        if quantized:
            q = x if x.dtype == jnp.uint8 else jnp.round(x.astype(dt) * 255).astype(jnp.uint8)
            fc = jnp.concatenate([q, 255 - q])
            return fc, jnp.asarray(255 * x.shape[0], dt)
        x = x.astype(dt)
        fc = jnp.concatenate([x, 1 - x])
        return fc, fc.sum()

    def rsum(a):
        """``|a|`` along the last axis (int32 when quantized: :func:`two_stage`)."""
        return two_stage(a) if quantized else a.sum(-1)

    def two_stage(m):
        """Exact int32 sum of uint8 ``m [..., cols]`` in two stages: first over ``g``
        column blocks element-wise (vectorises well; uint16 holds 8 uint8 values),
        then along the row: ~20x faster on XLA:CPU than one uint8 -> int32 sum."""
        cols = m.shape[-1]
        g = max(d for d in range(1, 9) if cols % d == 0)
        part = m.reshape(m.shape[:-1] + (g, cols // g)).astype(jnp.uint16).sum(-2, dtype=jnp.uint16)
        return part.sum(-1, dtype=jnp.int32)

    def overlap(w, fc, dt):
        """``|fc ∧ w_k|`` for every row of ``w [..., rows, cols]``, as float ``[..., rows]``.

        The sum runs in two stages, first over ``g`` column blocks element-wise
        (vectorises well; uint16 holds 8 uint8 values without overflow), then
        along the rows: ~2-3x faster on CPU than one long reduction.
        """
        m = jnp.minimum(w, fc)
        if quantized:
            return two_stage(m).astype(dt)
        cols = m.shape[-1]
        g = max(d for d in range(1, 9) if cols % d == 0)
        return m.reshape(m.shape[:-1] + (g, cols // g)).sum(-2).sum(-1)

    def overlap_prefix(w, fc, bound, dt, need=None):
        """:func:`overlap` of the first ``bound`` rows only (others 0), in row blocks.

        ``bound`` is the fill count ``n`` (rows past it are empty). ``need``
        (optional ``[rows]`` bool): row blocks with no needed row are skipped
        (their overlaps are 0). Under ``vmap`` a custom batching rule runs the
        block loop to the batch's largest fill with an unbatched counter (and
        skips a block only if no example needs it), so blocks stay contiguous
        slices (not gathers). ``w`` is threaded through the loop and returned:
        callers must use the returned matrix for their row write, else XLA
        keeps the loop's operand alive by copying the whole matrix every step.

        Returns:
          ``(overlaps [rows] (float dt), w)``.
        """
        if need is None:
            need = jnp.ones(w.shape[:1], bool)
        return _prefix_fn(jnp.dtype(dt))(w, fc, jnp.asarray(bound, jnp.int32), need)

    def _prefix_loop(w, fc, bound, need, dt, axis):
        rows = w.shape[axis]
        block = min(_BLOCK, rows)
        n_blocks = (jnp.minimum(bound, rows) + block - 1) // block

        def body(b, carry):
            acc, w = carry
            start = jnp.minimum(b * block, rows - block)
            nb = jax.lax.dynamic_slice_in_dim(need, start, block, axis=axis)
            # slice inside the branch: a skipped block is never read
            val = jax.lax.cond(
                jnp.any(nb),
                lambda: overlap(jax.lax.dynamic_slice_in_dim(w, start, block, axis=axis), fc, dt),
                lambda: jnp.zeros(nb.shape, dt))
            return jax.lax.dynamic_update_slice_in_dim(acc, val, start, axis), w

        return jax.lax.fori_loop(0, n_blocks, body, (jnp.zeros(w.shape[:axis + 1], dt), w))

    def _batch_all(axis_size, args, batched):
        """``args`` with a leading batch axis on each (unbatched ones broadcast), for the
        custom batching rules."""
        return tuple(a if b else jnp.broadcast_to(a, (axis_size,) + a.shape)
                     for a, b in zip(args, batched, strict=True))

    @functools.cache
    def _prefix_fn(dt):
        @jax.custom_batching.custom_vmap
        def f(w, fc, bound, need):
            return _prefix_loop(w, fc, bound, need, dt, 0)

        @f.def_vmap
        def rule(axis_size, in_batched, w, fc, bound, need):
            w, fc, need = _batch_all(axis_size, (w, fc, need), in_batched[:2] + in_batched[3:])
            if in_batched[2]:
                bound = jnp.max(bound)
            return _prefix_loop(w, fc[:, None, :], bound, need, dt, 1), (True, True)

        return f

    def overlap_rows(w, fc, need, dt):
        """:func:`overlap` of the rows flagged in ``need [rows]`` only (others 0).

        One row per loop iteration, gathered by index; under ``vmap`` a custom
        batching rule gathers one needed row per example per iteration and runs
        to the batch's largest count. ``w`` is threaded through (see
        :func:`overlap_prefix`).

        Returns:
          ``(overlaps [rows] (float dt), w)``.
        """
        return _rows_fn(jnp.dtype(dt))(w, fc, need)

    def _rows_loop(w, fc, need, dt):  # batched: w [B, rows, C], fc [B, C], need [B, rows]
        size, rows = need.shape
        flat = need.reshape(-1)
        total = flat.sum(dtype=jnp.int32)
        lanes = size  # (example, row) pairs per iteration, from any examples

        def run(w):
            wf = w.reshape(size * rows, w.shape[-1])

            def body(_, carry):
                acc, left, wf = carry
                # the next `lanes` needed (example, row) pairs (top_k of a 0/1 mask)
                val, ii = jax.lax.top_k(left, lanes)
                ii = ii.astype(jnp.int32)
                r = wf.at[ii].get(mode="promise_in_bounds")  # [lanes, C]
                f = fc.at[ii // rows].get(mode="promise_in_bounds")
                v = jnp.where(val > 0, overlap(r, f, dt), 0)
                return (acc.at[ii].add(v, mode="promise_in_bounds"),
                        left.at[ii].set(0, mode="promise_in_bounds"), wf)

            n_it = (total + lanes - 1) // lanes
            acc, _, wf = jax.lax.fori_loop(
                0, n_it, body, (jnp.zeros(flat.shape, dt), flat.astype(jnp.float32), wf))
            return acc.reshape(need.shape), wf.reshape(w.shape)

        return jax.lax.cond(total > 0, run, lambda w: (jnp.zeros(need.shape, dt), w), w)

    @functools.cache
    def _rows_fn(dt):
        @jax.custom_batching.custom_vmap
        def f(w, fc, need):
            acc, w = _rows_loop(w[None], fc[None], need[None], dt)
            return acc[0], w[0]

        @f.def_vmap
        def rule(axis_size, in_batched, w, fc, need):
            w, fc, need = _batch_all(axis_size, (w, fc, need), in_batched)
            return _rows_loop(w, fc, need, dt), (True, True)

        return f

    def prepare(X):
        """Per-bank table for the runners: ``P[s, u] = |fc(X_s) ∧ fc(X_u)|``, the
        overlap of any input with a node that is still a copy of input ``u``
        (exact integers in quantized mode), ``[n, n]``, and the complement codes
        ``[n, 2·dim]`` of the inputs; None when not used."""
        if not (quantized and lam == 1.0) or X.shape[0] > _TABLE_MAX:
            return None
        dt = fdtype()
        codes = jax.vmap(lambda x: code(x, dt)[0])(X)
        return jax.lax.map(lambda c: overlap(codes, c, dt), codes), codes

    def shrink(old, inp):
        """Eq. 3.4 (fast learning: the element-wise minimum, exactly)."""
        m = jnp.minimum(old, inp)
        return m if lam == 1.0 else lam * m + (1 - lam) * old

    def room_code(r, n_rooms, dt):
        oh = jax.nn.one_hot(r, n_rooms, dtype=dt)
        return jnp.concatenate([oh, 1 - oh], axis=-1)

    def init(dim, n_rooms):
        dim = check_int("dim", dim, min_value=1)
        n_rooms = check_int("n_rooms", n_rooms, min_value=1)
        dt = fdtype()
        wdt = jnp.uint8 if quantized else dt
        sdt = jnp.int32 if quantized else dt
        z = jnp.zeros((), jnp.int32)
        return HaramState(
            w=jnp.full((capacity, 2 * dim), one, wdt),
            w_sum=jnp.zeros((capacity,), sdt),
            wr=jnp.ones((capacity, 2 * n_rooms), dt),
            room=jnp.full((capacity,), -1, jnp.int32),
            count=jnp.zeros((capacity,), jnp.int32),
            n=z, overflow=z,
            cluster=jnp.full((capacity,), -1, jnp.int32),
            cw=jnp.full((cluster_capacity, 2 * dim), one, wdt),
            cw_sum=jnp.zeros((cluster_capacity,), sdt),
            n_clusters=z, cluster_overflow=z,
            src=jnp.full((capacity,), -1, jnp.int32),
            rep=jnp.full((capacity,), -1, jnp.int32),
            crep=jnp.full((cluster_capacity,), -1, jnp.int32),
        )

    def code_of(x, dt, fc):
        """``code(x)``, or with the already computed code ``fc`` of ``x``."""
        if fc is None:
            return code(x, dt)
        if quantized:
            return fc, jnp.asarray(255 * (fc.shape[-1] // 2), dt)
        return fc, fc.sum()

    def update(state, x, room, num=None, cnum=None, i=None, fc=None):
        dt = state.wr.dtype
        cap = state.w.shape[0]
        n_rooms = state.wr.shape[1] // 2
        room = jnp.asarray(room, jnp.int32)
        fc, fcs = code_of(x, dt, fc)
        if num is None:
            num, w = overlap_prefix(state.w, fc, state.n, dt)
            state = state._replace(w=w)
        valid = jnp.arange(cap) < state.n
        same = valid & (state.room == room)
        rc = room_code(room, n_rooms, dt)
        if rule == "mlaram":
            # MLARAM: only same-label-set nodes compete; others have activation 0.
            act = jnp.where(same, num / (choice_alpha_u + state.w_sum.astype(dt)), 0)
            passing = same & (num / fcs > vigilance) & (jnp.max(act) != 0)
            win = _last_argmax(jnp.where(passing, act, -jnp.inf))
            best_same = _last_argmax(jnp.where(same, act, -jnp.inf))
        else:
            lab = jnp.minimum(state.wr, rc).sum(-1)
            act = (gamma * num / (alpha_phi_u + state.w_sum.astype(dt))
                   + (1 - gamma) * lab / (alpha_r + state.wr.sum(-1)))
            passing = valid & (num / fcs >= rho_phi) & (lab / n_rooms >= rho_r)
            win = jnp.argmax(jnp.where(passing, act, -jnp.inf))
            best_same = jnp.argmax(jnp.where(same, act, -jnp.inf))
        found = passing.any()
        full = state.n >= cap
        commit = ~found & ~full
        over = ~found & full
        modify = found | (over & same.any())
        write = commit | modify
        j = jnp.where(found, win, jnp.where(commit, jnp.minimum(state.n, cap - 1), best_same))

        old = state.w[j]
        unity = jnp.full_like(fc, one)
        row = jnp.where(commit, shrink(unity, fc), shrink(old, fc))
        row = jnp.where(write, row, old)
        if quantized and lam == 1.0:
            # |fc ∧ w_j| is num[j] (exact integers); a new node is fc itself
            row_sum = jnp.where(commit, fcs, jnp.where(modify, num[j], state.w_sum[j]))
            row_sum = row_sum.astype(jnp.int32)
        else:
            row_sum = rsum(row)
        old_r = state.wr[j]
        if lam_r == 1.0:
            rrow = jnp.where(commit, rc, jnp.minimum(old_r, rc))
        else:
            rrow = jnp.where(commit, lam_r * rc + (1 - lam_r),
                             lam_r * jnp.minimum(old_r, rc) + (1 - lam_r) * old_r)
        rrow = jnp.where(write, rrow, old_r)
        new = state._replace(
            w=_set_row(state.w, j, row),
            w_sum=_put(state.w_sum, j, jnp.where(write, row_sum, state.w_sum[j])),
            wr=_put(state.wr, j, rrow),
            room=_put(state.room, j, jnp.where(commit, room, state.room[j])),
            count=_put(state.count, j, state.count[j] + write.astype(jnp.int32)),
            src=_put(state.src, j, jnp.where(
                write, jnp.where(commit, -1 if i is None else i, -1), state.src[j])),
            rep=_put(state.rep, j, jnp.where(commit, -1 if i is None else i, state.rep[j])),
            n=state.n + commit.astype(jnp.int32),
            overflow=state.overflow + over.astype(jnp.int32),
        )
        if not hierarchical:
            return new
        return _cluster_update(new, j, row, row_sum, commit, modify, dt, cnum)

    def _cluster_update(state, j, p, p_sum, commit, modify, dt, cnum):
        ccap = state.cw.shape[0]
        if cnum is None:  # else |x ∧ C| from the scoring pass: a new node is p = x (λ = 1)
            cnum, cw = overlap_prefix(state.cw, p, state.n_clusters, dt)
            state = state._replace(cw=cw)
        cvalid = jnp.arange(ccap) < state.n_clusters
        choice = jnp.where(cvalid, cnum / (cluster_alpha + state.cw_sum.astype(dt)), -jnp.inf)
        passing = cvalid & (cnum / p_sum.astype(dt) >= cluster_vigilance)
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
        if quantized and lam == 1.0:
            # C <= every member's prototype, so C ∧ p = C ∧ x for a member's update
            # and a new node is p = x: |crow| is cnum[c] (exact integers)
            crow_sum = jnp.where(c_new, p_sum, cnum[c].astype(jnp.int32))
        else:
            crow_sum = rsum(crow)
        return state._replace(
            cw=_set_row(state.cw, c, crow),
            cw_sum=_put(state.cw_sum, c, jnp.where(touch, crow_sum, state.cw_sum[c])),
            cluster=_put(state.cluster, j, jnp.where(commit, c, state.cluster[j])),
            crep=_put(state.crep, c, jnp.where(c_new, state.rep[j], state.crep[c])),
            n_clusters=state.n_clusters + c_new.astype(jnp.int32),
            cluster_overflow=state.cluster_overflow + c_over.astype(jnp.int32),
        )

    def active_nodes(state, fc, dt, cnum):
        cap = state.w.shape[0]
        valid = jnp.arange(cap) < state.n
        if not hierarchical:
            return valid
        ccap = state.cw.shape[0]
        if cnum is None:
            cnum, _ = overlap_prefix(state.cw, fc, state.n_clusters, dt)
        cvalid = jnp.arange(ccap) < state.n_clusters
        choice = jnp.where(cvalid, cnum / (cluster_alpha + state.cw_sum.astype(dt)), -jnp.inf)
        k = min(top_clusters, ccap)
        _, top = jax.lax.top_k(choice, k)
        chosen = jnp.zeros((ccap,), bool).at[top].set(cvalid[top])
        return valid & chosen[jnp.maximum(state.cluster, 0)]

    def scores(state, x, num=None, cnum=None, fc=None):
        dt = state.wr.dtype
        n_rooms = state.wr.shape[1] // 2
        fc, _ = code_of(x, dt, fc)
        if num is None:
            num, _ = overlap_prefix(state.w, fc, state.n, dt)
        active = active_nodes(state, fc, dt, cnum)
        any_active = active.any()
        if rule == "mlaram":
            a = num / (predict_alpha_u + state.w_sum.astype(dt))
            a_max = jnp.max(jnp.where(active, a, -jnp.inf))
            a_min = jnp.min(jnp.where(active, a, jnp.inf))
            a_max_safe = jnp.where(any_active & (a_max > 0), a_max, 1)
            # MLARAM keeps the sorted prefix until (a_w - a_i)/a_w > t·(a_w - a_min);
            # that quantity is monotone along the sort, so the prefix is this set.
            sel = active & ~((a_max_safe - a) / a_max_safe > threshold * (a_max - a_min))
            wgt = jnp.where(sel, a, 0)
            oh = jax.nn.one_hot(state.room, n_rooms, dtype=dt)
            total = wgt.sum()
            s = (wgt * state.count.astype(dt)) @ oh / jnp.where(total > 0, total, 1)
            return jnp.where(any_active & (total > 0), s, jnp.zeros_like(s))
        rooms_code = room_code(jnp.arange(n_rooms), n_rooms, dt)  # [R, 2R]
        lab = jnp.minimum(state.wr[:, None, :], rooms_code[None]).sum(-1)  # [cap, R]
        t = (gamma * (num / (alpha_phi_u + state.w_sum.astype(dt)))[:, None]
             + (1 - gamma) * lab / (alpha_r + state.wr.sum(-1))[:, None])
        # Room r's score: the best T_k among the active nodes of room r.
        own = active[:, None] & (state.room[:, None] == jnp.arange(n_rooms)[None])
        best = jnp.max(jnp.where(own, t, -jnp.inf), axis=0)
        return jnp.where(own.any(0), best, jnp.zeros_like(best))

    def step(state, x, room, t, i=None, table=None):
        """scores then update, sharing one pass over the nodes (and clusters).

        With the sample index ``i`` and :func:`prepare`'s ``table``, nodes that
        are still copies of an input take their overlap from the table and row
        blocks made only of such nodes are skipped."""
        if table is not None and rule == "mlaram" and lam == 1.0 and _BOUNDED:
            return bounded_step(state, x, jnp.asarray(room, jnp.int32), i, table)
        dt = state.wr.dtype
        if table is None:
            fc = code(x, dt)[0]
            num, w = overlap_prefix(state.w, fc, state.n, dt)
        else:
            single = state.src >= 0
            fc = table[1][i]
            looked = table[0][i][jnp.maximum(state.src, 0)]
            num, w = overlap_prefix(state.w, fc, state.n, dt, need=~single)
            num = jnp.where(single, looked, num)
        state = state._replace(w=w)
        cnum = None
        if hierarchical:
            cnum, cw = overlap_prefix(state.cw, fc, state.n_clusters, dt)
            state = state._replace(cw=cw)
        s = scores(state, x, num, cnum, fc)
        return update(state, x, room, num, cnum if lam == 1.0 else None,
                      None if table is None else i, fc), s

    def bounded_step(state, x, room, i, table):
        """:func:`step` (MLARAM rule, with the table) computing exact overlaps only
        for the nodes (and clusters) that can change its outputs.

        Every node's box contains the input that committed it (``w <= fc(X_rep)``),
        so with ``P = table[i][rep]`` and the box width ``wid = |fc| - |w|``:
        ``P - wid <= |fc ∧ w| <= min(|w|, P)`` (exact for a node that is still a
        copy of one input, ``wid = 0``). The outputs depend on the node overlaps
        only through: the vigilance test and choice of same-room nodes (match
        tracking), and the largest and smallest activation of the active nodes and
        the activations of the threshold-selected ones (scores). Exact overlaps are
        computed for every node whose bounds do not settle these (the same float
        expressions on the bounds: they are monotone in the overlap); the others
        take their upper bound, which changes none of the outputs. Clusters are
        all computed exactly (those still equal to one input from the table).
        Results equal :func:`step` bit for bit.
        """
        dt = state.wr.dtype
        cap = state.w.shape[0]
        fc, fcs = code_of(x, dt, table[1][i])
        pi = table[0][i]
        valid = jnp.arange(cap) < state.n
        ws = state.w_sum.astype(dt)
        known = state.rep >= 0
        pk = pi[jnp.maximum(state.rep, 0)]
        hi = jnp.where(known, jnp.minimum(ws, pk), ws)
        lo = jnp.where(known, jnp.maximum(pk - (fcs - ws), 0), 0)

        cnum = None
        if hierarchical:
            # all clusters (the top clusters need nearly all of them: their boxes are
            # wide, so their bounds are loose), except those still equal to one
            # input's code (|C| = |fc|, C <= fc(X_crep)), read from the table
            cexact = (state.crep >= 0) & (state.cw_sum.astype(dt) == fcs)
            cex, cw = overlap_prefix(state.cw, fc, state.n_clusters, dt, need=~cexact)
            state = state._replace(cw=cw)
            cnum = jnp.where(cexact, pi[jnp.maximum(state.crep, 0)], cex)
        active = active_nodes(state, fc, dt, cnum)

        same = valid & (state.room == room)

        def act(v):
            return jnp.where(same, v / (choice_alpha_u + ws), 0)

        def a_of(v):
            return v / (predict_alpha_u + ws)

        need = same & (hi / fcs > vigilance)  # may pass the vigilance test
        need |= same & (act(hi) >= jnp.max(act(lo)))  # may be the best same-room node
        need |= active & (a_of(hi) >= jnp.max(jnp.where(active, a_of(lo), -jnp.inf)))
        exact = lo >= hi  # bounds that meet are exact (a node still a copy of its input)
        need &= ~exact
        ex, w = overlap_rows(state.w, fc, need, dt)
        num, lo = jnp.where(need, ex, hi), jnp.where(need, ex, lo)
        # a_max is now exact; a_min lies in [amin_lo, amin_hi], the band in [b_lo, b_hi]
        a_max = jnp.max(jnp.where(active, a_of(num), -jnp.inf))
        a_max_safe = jnp.where(active.any() & (a_max > 0), a_max, 1)

        def band(num, lo):
            amin_lo = jnp.min(jnp.where(active, a_of(lo), jnp.inf))
            amin_hi = jnp.min(jnp.where(active, a_of(num), jnp.inf))
            return threshold * (a_max - amin_hi), threshold * (a_max - amin_lo), amin_hi

        def gap(v):
            return (a_max_safe - a_of(v)) / a_max_safe

        # nodes that the bounds do not rule out of the selection
        def unsettled(num, lo, done):
            """Computed nodes whose selection depends on where a_min lies."""
            b_lo, b_hi, _ = band(num, lo)
            g = gap(num)
            return (active & done & ((g > b_lo) != (g > b_hi))).any()

        need2 = active & ~need & ~exact & ~(gap(num) > band(num, lo)[1])

        def more(w, num, lo):
            ex2, w = overlap_rows(w, fc, need2, dt)
            num, lo = jnp.where(need2, ex2, num), jnp.where(need2, ex2, lo)
            done = need | need2 | exact
            # a computed node whose selection depends on a_min: make a_min exact
            need3 = (unsettled(num, lo, done) & active & ~done
                     & (a_of(lo) <= band(num, lo)[2]))
            ex3, w = overlap_rows(w, fc, need3, dt)
            return w, jnp.where(need3, ex3, num)

        # usually settled after the first pass: skip the rest for the whole group
        rest = _any_batch(need2.any() | unsettled(num, lo, need | exact))
        w, num = jax.lax.cond(rest, more, lambda w, num, lo: (w, num), w, num, lo)
        state = state._replace(w=w)

        s = scores(state, x, num, cnum, fc)
        return update(state, x, room, num, cnum, i, fc), s

    learner = Learner(init=init, update=lambda s, x, r: update(s, x, r),
                      scores=lambda s, x: scores(s, x))
    register_step(learner, step, prepare)
    return learner


def _unit(name, value):
    value = float(check_positive(name, value, allow_zero=True))
    if value > 1:
        raise ValueError(f"{name}: expected a value in [0, 1], got {value!r}")
    return value
