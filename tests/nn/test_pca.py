"""Tests of the linear spectrum code (jaxssl.nn.pca) against scikit-learn's PCA."""

import numpy as np
import pytest
from sklearn.decomposition import PCA

from jaxssl.nn import pca


def _spectra(seed, n):
    rng = np.random.default_rng(seed)
    f = np.linspace(0, 1, 255)[:, None]
    out = [np.clip(rng.uniform(0.3, 0.7) + rng.uniform(-0.2, 0.2) * (f - 0.5)
                   + 0.02 * rng.standard_normal((255, 255)), 0, 1) for _ in range(n)]
    return np.round(np.stack(out) * 255).astype(np.uint8)


def test_fit_matches_sklearn_and_codes_in_unit_interval():
    x = _spectra(0, 30)
    p = pca.fit_pca(x, k=4)
    ref = PCA(n_components=4, svd_solver="full").fit(x.reshape(30, -1).astype(np.float64) / 255)
    # same axes up to sign
    cos = np.abs(np.sum(p.components * ref.components_, axis=1))
    np.testing.assert_allclose(cos, 1.0, atol=1e-4)
    np.testing.assert_allclose(p.mean, ref.mean_, atol=1e-6)
    z = np.asarray(pca.encode_pca(p, x))
    s = ref.transform(x.reshape(30, -1).astype(np.float64) / 255)
    s *= np.sign(np.sum(p.components * ref.components_, axis=1))
    np.testing.assert_allclose(z, (s - s.min(0)) / (s.max(0) - s.min(0)), atol=1e-4)
    assert z.min() >= 0.0 and z.max() <= 1.0 and abs(z.max() - 1.0) < 1e-6


def test_encode_is_per_sample_and_batch_shape_agnostic():
    x = _spectra(1, 12)
    p = pca.fit_pca(x[:8], k=3)
    new = _spectra(2, 4)
    z = np.asarray(pca.encode_pca(p, new))
    assert z.shape == (4, 3) and z.min() >= 0 and z.max() <= 1
    np.testing.assert_allclose(np.asarray(pca.encode_pca(p, new[1])), z[1], atol=1e-5)
    np.testing.assert_allclose(np.asarray(pca.encode_pca(p, new.reshape(2, 2, 255, 255))),
                               z.reshape(2, 2, 3), atol=1e-5)


def test_bad_inputs_raise():
    x = _spectra(3, 5)
    with pytest.raises(ValueError, match="k"):
        pca.fit_pca(x, k=6)
    with pytest.raises(ValueError, match="spectra"):
        pca.fit_pca(x[:, :100], k=2)
    with pytest.raises(ValueError, match="spectra"):
        pca.fit_pca(x.astype(np.int32), k=2)
