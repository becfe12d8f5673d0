"""The README's "Use the kernels in your own JAX code" block runs and gives what it says."""

import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def _example() -> str:
    text = README.read_text()
    section = text.split("## Use the kernels in your own JAX code", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1, "the README's kernel section must hold exactly one python block"
    return blocks[0]


def test_readme_kernel_example():
    ns: dict = {}
    exec(compile(_example(), str(README), "exec"), ns)  # noqa: S102 - the README's own code
    # MUSIC through jit + vmap finds each of the 3 sources (grid 1 degree, first-order echoes)
    err = np.angle(np.exp(1j * (np.asarray(ns["found"]) - np.asarray(ns["true"]))))
    assert np.all(np.abs(np.degrees(err)) < 6), np.degrees(err)
    # the vmapped call equals the per-source calls
    one = np.asarray([ns["locate"](s) for s in ns["sources"]])
    np.testing.assert_array_equal(one, np.asarray(ns["found"]))
    # the gradient through GCC-PHAT and the renderer is finite and non-zero, matches a
    # central finite difference of the loss (a short one: GCC-PHAT of white noise makes the
    # loss rough on the millimetre scale), and a small step against it lowers the loss
    g = np.asarray(ns["g"])
    assert g.shape == (2,) and np.all(np.isfinite(g)) and np.any(g != 0)
    loss = jax.jit(ns["loss"])
    x0 = jnp.array([3.5, 3.0])
    h = 1e-4
    fd = [(float(loss(x0.at[i].add(h))) - float(loss(x0.at[i].add(-h)))) / (2 * h)
          for i in range(2)]
    np.testing.assert_allclose(g, fd, rtol=0.05, atol=0.02 * np.abs(fd).max())
    assert float(loss(x0 - 1e-4 * g / np.linalg.norm(g))) < float(ns["value"])
