"""Plain-Python reference of the thesis's HARAM equations 3.1-3.4 (+ cluster layer).

Written independently of jaxssl.learn: lists of nodes, one Python loop per
sample, NumPy only for element-wise min and sums.

  T_k = gamma |Phi∧w_k|/(alpha_phi+|w_k|) + (1-gamma) |R∧v_k|/(alpha_r+|v_k|)   (3.1)
  candidates tried in decreasing T (ties: lower k first)                       (3.2)
  accept if |Phi∧w|/|Phi| >= rho_phi and |R∧v|/|R| >= rho_r                     (3.3)
  w <- lam_phi (Phi∧w) + (1-lam_phi) w ; v <- lam_r (R∧v) + (1-lam_r) v          (3.4)
  no candidate: a new node, a unity node updated once by (3.4).
  full store: overflow += 1, update the best node of the same room (if any).

Scores for room r: max T_k(Phi, R_r) over the nodes committed with room r
(optionally only members of the top clusters), 0 if none.
"""

import numpy as np

from tests.reference.fuzzy_art import FuzzyART


def code(v):
    v = np.asarray(v, dtype=np.float64)
    return np.concatenate([v, 1.0 - v])


def room_code(r, n_rooms):
    oh = np.zeros(n_rooms)
    oh[r] = 1.0
    return code(oh)


class ThesisHARAM:
    def __init__(self, n_rooms, *, gamma, alpha_phi, alpha_r, rho_phi, rho_r, lambda_phi,
                 lambda_r, capacity, hierarchical=False, cluster_vigilance=0.7,
                 cluster_alpha=1e-13, top_clusters=3):
        self.R = n_rooms
        self.g, self.ap, self.ar = gamma, alpha_phi, alpha_r
        self.rp, self.rr, self.lp, self.lr = rho_phi, rho_r, lambda_phi, lambda_r
        self.capacity = capacity
        self.w, self.v, self.room, self.count, self.cluster = [], [], [], [], []
        self.overflow = 0
        self.hier = hierarchical
        self.top = top_clusters
        self.art = FuzzyART(cluster_vigilance, cluster_alpha) if hierarchical else None

    def _T(self, P, Rc, k):
        a = np.minimum(P, self.w[k]).sum() / (self.ap + self.w[k].sum())
        b = np.minimum(Rc, self.v[k]).sum() / (self.ar + self.v[k].sum())
        return self.g * a + (1 - self.g) * b

    def update(self, x, r):
        P, Rc = code(x), room_code(r, self.R)
        T = [(-self._T(P, Rc, k), k) for k in range(len(self.w))]
        winner = None
        for _, k in sorted(T):
            if (np.minimum(P, self.w[k]).sum() / P.sum() >= self.rp
                    and np.minimum(Rc, self.v[k]).sum() / Rc.sum() >= self.rr):
                winner = k
                break
        if winner is None and len(self.w) >= self.capacity:
            self.overflow += 1
            same = [(t, k) for t, k in sorted(T) if self.room[k] == r]
            if not same:
                return
            winner = same[0][1]
        if winner is None:
            w1, v1 = np.ones_like(P), np.ones_like(Rc)
            self.w.append(self.lp * np.minimum(P, w1) + (1 - self.lp) * w1)
            self.v.append(self.lr * np.minimum(Rc, v1) + (1 - self.lr) * v1)
            self.room.append(r)
            self.count.append(1)
            if self.hier:
                self.cluster.append(self.art.present(self.w[-1]))
            return
        k = winner
        self.w[k] = self.lp * np.minimum(P, self.w[k]) + (1 - self.lp) * self.w[k]
        self.v[k] = self.lr * np.minimum(Rc, self.v[k]) + (1 - self.lr) * self.v[k]
        self.count[k] += 1
        if self.hier:
            self.art.shrink(self.cluster[k], self.w[k])

    def scores(self, x):
        P = code(x)
        active = list(range(len(self.w)))
        if self.hier and self.art.w:
            ch = self.art.choice(P)
            top = sorted(range(len(ch)), key=lambda j: (-ch[j], j))[: self.top]
            active = [k for k in active if self.cluster[k] in top]
        out = np.zeros(self.R)
        for r in range(self.R):
            Rc = room_code(r, self.R)
            ts = [self._T(P, Rc, k) for k in active if self.room[k] == r]
            out[r] = max(ts) if ts else 0.0
        return out
