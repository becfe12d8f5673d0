"""HARAM's validated settings (:class:`HaramConfig`) and fixed-capacity state (:class:`HaramState`).

References: Tan, "Adaptive Resonance Associative Map", Neural Networks, 1995;
Benites & Sapozhnikova, "HARAM: a hierarchical ARAM neural network for
large-scale text classification", ICDMW, 2015.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["HaramConfig", "HaramState", "init_state"]


class HaramConfig(NamedTuple):
    """HARAM's hyper-parameters, validated (:func:`jaxssl.learn.haram`); hashable.

    Rates and thresholds are Python floats; ``lam`` / ``lam_r`` are λ of eq. 3.4 on
    the input / label side, ``gamma`` … ``rho_r`` the thesis rule's parameters.
    """

    rule: str
    vigilance: float
    threshold: float
    capacity: int
    lam: float
    lam_r: float
    choice_alpha: float
    predict_alpha: float
    hierarchical: bool
    cluster_vigilance: float
    top_clusters: int
    quantized: bool
    cluster_capacity: int
    gamma: float
    alpha_phi: float
    alpha_r: float
    rho_phi: float
    rho_r: float

    @property
    def one(self):
        """The value of an empty prototype entry (1, or 255 when quantized)."""
        return 255 if self.quantized else 1.0

    @property
    def scale(self) -> float:
        """α in the overlap's units (1/255 when quantized)."""
        return 255.0 if self.quantized else 1.0

    @property
    def fast(self) -> bool:
        """Fast learning (λ = 1): a node's new prototype is ``fc ∧ w`` exactly."""
        return self.lam == 1.0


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


def init_state(cfg: HaramConfig, dim: int, n_rooms: int, dt) -> HaramState:
    """The empty state: ``cfg.capacity`` node slots of ``2·dim`` (float ``dt``, or uint8
    when quantized) and ``cfg.cluster_capacity`` cluster slots."""
    wdt = jnp.uint8 if cfg.quantized else dt
    sdt = jnp.int32 if cfg.quantized else dt
    cap, ccap = cfg.capacity, cfg.cluster_capacity
    z = jnp.zeros((), jnp.int32)
    return HaramState(
        w=jnp.full((cap, 2 * dim), cfg.one, wdt),
        w_sum=jnp.zeros((cap,), sdt),
        wr=jnp.ones((cap, 2 * n_rooms), dt),
        room=jnp.full((cap,), -1, jnp.int32),
        count=jnp.zeros((cap,), jnp.int32),
        n=z, overflow=z,
        cluster=jnp.full((cap,), -1, jnp.int32),
        cw=jnp.full((ccap, 2 * dim), cfg.one, wdt),
        cw_sum=jnp.zeros((ccap,), sdt),
        n_clusters=z, cluster_overflow=z,
        src=jnp.full((cap,), -1, jnp.int32),
        rep=jnp.full((cap,), -1, jnp.int32),
        crep=jnp.full((ccap,), -1, jnp.int32),
    )
