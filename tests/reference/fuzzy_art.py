"""Plain NumPy Fuzzy ART (Carpenter, Grossberg & Rosen 1991), reference for tests.

Inputs are presented already complement-coded. Choice T_j = |I∧w_j|/(alpha+|w_j|),
match |I∧w_j|/|I| >= rho tried in choice order (ties: lower index first), else a
new category w = I; resonance w_j <- w_j ∧ I (fast learning). ``shrink`` lets a
caller tighten a category around a member whose own box shrank.
"""

import numpy as np


class FuzzyART:
    def __init__(self, rho, alpha, capacity=None):
        self.rho, self.alpha, self.capacity = rho, alpha, capacity
        self.w = []
        self.overflow = 0

    def present(self, I):
        I = np.asarray(I, dtype=np.float64)
        choices = []
        for j, w in enumerate(self.w):
            ov = np.minimum(I, w).sum()
            choices.append((-(ov / (self.alpha + w.sum())), j, ov))
        for _, j, ov in sorted(choices):
            if ov / I.sum() >= self.rho:
                self.w[j] = np.minimum(self.w[j], I)
                return j
        if self.capacity is not None and len(self.w) >= self.capacity:
            self.overflow += 1
            j = sorted(choices)[0][1]
            self.w[j] = np.minimum(self.w[j], I)
            return j
        self.w.append(I.copy())
        return len(self.w) - 1

    def shrink(self, j, I):
        self.w[j] = np.minimum(self.w[j], np.asarray(I, dtype=np.float64))

    def choice(self, I):
        I = np.asarray(I, dtype=np.float64)
        return [np.minimum(I, w).sum() / (self.alpha + w.sum()) for w in self.w]
