"""jaxssl: JAX-vectorized batch simulator and learner for robot sound source
localization (SSL) in multi-room homes.

Subpackages (one stage each, in the order data flows):
``arrays``, ``signal``, ``doa``, ``learn``, ``nn``, ``scene``, ``data``,
``explore``, ``eval``. Import them explicitly, e.g. ``from jaxssl import doa``.
"""

__version__ = "0.1.0"
__all__ = ["__version__"]
