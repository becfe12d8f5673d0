"""Auto-encoder architectures: :class:`AEConfig`, the named :data:`CONFIGS` and their MAC counts.

Every configuration maps one channel's 255 x 255 log spectrum to a 256-d code through VALID
convolutions whose mirrored transposed convolutions reproduce the input size exactly:

- ``'thesis'``: the thesis encoder (kernel/stride/channels) 5x5/2/128, 4x4/2/128, 4x4/2/256,
  4x4/2/256, 4x4/2/512, 4x4/2/512, 2x2/2/1024, 1x1/1/256 (spatial 255->126->62->30->14->6->2->1->1):
  1.83 GMAC encoder, 3.66 GMAC auto-encoder per spectrum.
- ``'compact'``: the same geometry with channels 8/16/32/32/64/64/128/256: 23.1 MMAC encoder,
  79x fewer than ``'thesis'``.
- ``'compact-std'``: ``'compact'`` on per-spectrum standardised input (``input_norm``).

References: Zhang, "Sound Source Localization in Complex Indoor Environment: A Self-Supervised
Incremental Learning Approach", M.S. thesis, UCLA, 2019
(Fig. 2.2, Sec. 2.1).
"""

from __future__ import annotations

import dataclasses

from jaxssl._checks import check_choice

__all__ = ["AEConfig", "CONFIGS", "GEOMETRY", "SPECTRUM_SHAPE", "EMBED_DIM", "INPUT_NORMS",
           "STANDARD_STD", "resolve_config", "config_key", "macs"]

SPECTRUM_SHAPE = (255, 255)
EMBED_DIM = 256
INPUT_NORMS = ("minmax", "standardize")
#: Standard deviation of a spectrum after ``input_norm='standardize'`` (about the mean per-channel
#: standard deviation of min-max scaled thesis-lab spectra, 0.16, so that clipping to [0, 1] at
#: 0.5 +- 3.1 sd touches few pixels).
STANDARD_STD = 0.16


@dataclasses.dataclass(frozen=True)
class AEConfig:
    """An auto-encoder architecture.

    Attributes:
      name: label stored with the parameters.
      layers: encoder layers ``(kernel, stride, channels)``, VALID padding; the decoder mirrors
        them with transposed convolutions. The last layer's channels are the code size.
      slope: Leaky-ReLU negative slope (0.2; the original code's ``LeakyReLU(True)`` was 1.0).
      bn_momentum: BatchNorm running-average momentum (flax convention; 0.9 = PyTorch 0.1).
      input_norm: ``'minmax'`` (spectra used as given: the thesis's per-spectrogram min-max) or
        ``'standardize'`` (each spectrum re-scaled to mean 0.5 and standard deviation
        ``STANDARD_STD`` before the auto-encoder sees it, see
        :func:`jaxssl.nn.model.normalize_input`). The model encodes and reconstructs the
        normalised spectrum.
    """

    name: str
    layers: tuple[tuple[int, int, int], ...]
    slope: float = 0.2
    bn_momentum: float = 0.9
    input_norm: str = "minmax"

    def spatial_sizes(self, size: int = SPECTRUM_SHAPE[0]) -> tuple[int, ...]:
        """Encoder feature-map sizes, input first (VALID: ``(n - k) // s + 1``)."""
        out = [size]
        for k, s, _ in self.layers:
            out.append((out[-1] - k) // s + 1)
        return tuple(out)

    def to_dict(self) -> dict:
        """JSON form (stored in checkpoints); ``input_norm`` only when not ``'minmax'``."""
        d = {"name": self.name, "layers": [list(layer) for layer in self.layers],
             "slope": float(self.slope), "bn_momentum": float(self.bn_momentum)}
        if self.input_norm != "minmax":  # keeps hashes / checkpoints of older configs unchanged
            d["input_norm"] = self.input_norm
        return d

    @classmethod
    def from_dict(cls, d: dict) -> AEConfig:
        """Inverse of :meth:`to_dict`."""
        return cls(name=str(d["name"]), layers=tuple(tuple(int(v) for v in layer)
                                                     for layer in d["layers"]),
                   slope=float(d["slope"]), bn_momentum=float(d["bn_momentum"]),
                   input_norm=str(d.get("input_norm", "minmax")))


#: Kernel and stride of the thesis's eight encoder layers (255 -> 1 with VALID padding).
GEOMETRY = ((5, 2), (4, 2), (4, 2), (4, 2), (4, 2), (4, 2), (2, 2), (1, 1))
_COMPACT = tuple((k, s, c) for (k, s), c in zip(GEOMETRY, (8, 16, 32, 32, 64, 64, 128, 256),
                                                 strict=True))
CONFIGS: dict[str, AEConfig] = {
    "thesis": AEConfig("thesis", tuple((k, s, c) for (k, s), c in
                                       zip(GEOMETRY, (128, 128, 256, 256, 512, 512, 1024, 256),
                                           strict=True))),
    "compact": AEConfig("compact", _COMPACT),
    # 'compact' on per-spectrum standardised input (evals/diag_ae_arm.py: the min-max scaling's
    # per-channel offset/scale, set by single extreme pixels, otherwise dominates the codes)
    "compact-std": AEConfig("compact-std", _COMPACT, input_norm="standardize"),
}


def config_key(cfg: AEConfig) -> dict:
    """The config's cache-key form: what ``jaxssl.cache`` made of an :class:`AEConfig` before
    ``input_norm`` existed, plus ``input_norm`` only when it is not ``'minmax'`` (so checkpoints
    trained before the field was added keep their keys)."""
    d = {"__dc__": "AEConfig", "name": cfg.name, "layers": cfg.layers, "slope": cfg.slope,
         "bn_momentum": cfg.bn_momentum}
    if cfg.input_norm != "minmax":
        d["input_norm"] = cfg.input_norm
    return d


def resolve_config(config) -> AEConfig:
    """A config name or :class:`AEConfig` -> a validated :class:`AEConfig`.

    Raises:
      ValueError: unknown name or ``input_norm``, or layers that do not reduce 255 x 255 to
        1 x 1 x 256 in a way the mirrored decoder inverts exactly.
    """
    if isinstance(config, AEConfig):
        cfg = config
    else:
        check_choice("config", config, tuple(CONFIGS))
        cfg = CONFIGS[config]
    check_choice("config.input_norm", cfg.input_norm, INPUT_NORMS)
    sizes = cfg.spatial_sizes()
    if sizes[-1] != 1:
        raise ValueError(f"config {cfg.name!r}: encoder must reduce 255 x 255 to 1 x 1, "
                         f"got spatial sizes {sizes}")
    if cfg.layers[-1][2] != EMBED_DIM:
        raise ValueError(f"config {cfg.name!r}: last layer must have {EMBED_DIM} channels")
    # The transposed-conv decoder reproduces the sizes only if no input row was dropped.
    for (k, s, _), n_in, n_out in zip(cfg.layers, sizes[:-1], sizes[1:], strict=True):
        if (n_out - 1) * s + k != n_in or k < s:
            raise ValueError(f"config {cfg.name!r}: layer (k={k}, s={s}) maps {n_in} -> {n_out}, "
                             "which the mirrored decoder cannot invert exactly")
    return cfg


def macs(config="compact") -> dict[str, int]:
    """Multiply-accumulates per 255 x 255 spectrum: ``{'encoder', 'decoder', 'total'}``.

    A conv layer costs ``out_h * out_w * k * k * c_in * c_out``; a transposed conv costs
    ``in_h * in_w * k * k * c_in * c_out`` (each input pixel scatters a k x k x c_out patch).
    BatchNorm and activations are not counted.
    """
    cfg = resolve_config(config)
    sizes = cfg.spatial_sizes()
    enc = dec = 0
    c_in = 1
    for (k, _, c), n_out in zip(cfg.layers, sizes[1:], strict=True):
        enc += n_out * n_out * k * k * c_in * c
        dec += n_out * n_out * k * k * c * c_in  # the mirrored transposed conv, from n_out
        c_in = c
    return {"encoder": enc, "decoder": dec, "total": enc + dec}
