"""The networks of the sound-as-pretext arms (flax): a MobileNet-V2-like CNN and its variants.

* :class:`MobileNetLike`: inverted residual blocks (1x1 expand, 3x3 depthwise,
  1x1 project, residual when the shape allows), BatchNorm and ReLU6; ~0.9 M
  parameters at ``width=1`` on 128 x 80 RGB. Output ``n_out`` = 3 (position)
  plus the pretext targets (9, 3 or 192 audio features).
* :class:`AutoencoderPretext` (AaP): the same encoder to a 128-d bottleneck, a
  transposed-convolution decoder back to the image and a 3-layer position head.
* :class:`FusionNet` (SF): the CNN's pooled features, a 4-layer audio MLP and
  3 fusion layers.
* :class:`AudioMLP` (AO): 5 dense layers on the audio features (~60 k parameters).

The depthwise convolution is written as a sum of nine shifted, per-channel
products (the same function as ``lax.conv`` with ``feature_group_count =
channels``), whose gradient XLA's CPU backend computes far faster.

References: M. Sandler et al., "MobileNetV2: Inverted Residuals and Linear
Bottlenecks", CVPR 2018; M. Nava et al., IEEE RA-L 7(2), 2022 (the arms).
"""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp

__all__ = [
    "MobileNetLike",
    "AutoencoderPretext",
    "FusionNet",
    "AudioMLP",
    "depthwise3x3",
    "MIN_SIZE",
    "STAGES",
]

#: (expansion, channels, repeats, stride) per stage, as MobileNetV2 up to 160 channels.
STAGES = ((1, 16, 1, 1), (6, 24, 2, 2), (6, 32, 3, 2), (6, 64, 3, 2), (6, 96, 2, 1),
          (6, 160, 2, 2))
#: Total stride of the CNN; image sides must be multiples of it.
MIN_SIZE = 32


def _ch(c: int, width: float) -> int:
    return max(8, int(round(c * width / 8)) * 8)


def depthwise3x3(x, kernel, stride: int):
    """3 x 3 depthwise convolution with 'SAME' padding.

    Args:
      x: ``[B, H, W, C]``; kernel: ``[3, 3, C]``; stride: 1 or 2 (static).

    Returns:
      ``[B, ceil(H/stride), ceil(W/stride), C]``, equal to
      ``lax.conv_general_dilated(x, kernel[:, :, None], stride, 'SAME', feature_group_count=C)``
      when ``H, W`` are multiples of ``stride``.
    """
    h, w = x.shape[1], x.shape[2]
    ho, wo = -(-h // stride), -(-w // stride)
    pad_h = max((ho - 1) * stride + 3 - h, 0)
    pad_w = max((wo - 1) * stride + 3 - w, 0)
    xp = jnp.pad(x, ((0, 0), (pad_h // 2, pad_h - pad_h // 2), (pad_w // 2, pad_w - pad_w // 2),
                     (0, 0)))
    out = 0.0
    for i in range(3):
        for j in range(3):
            out = out + xp[:, i:i + stride * (ho - 1) + 1:stride,
                           j:j + stride * (wo - 1) + 1:stride, :] * kernel[i, j]
    return out


class _Depthwise(nn.Module):
    stride: int

    @nn.compact
    def __call__(self, x):
        k = self.param("kernel", nn.initializers.variance_scaling(1.0, "fan_in", "normal",
                                                                  in_axis=(0, 1), out_axis=2),
                       (3, 3, x.shape[-1]))
        return depthwise3x3(x, k, self.stride)


class _Inverted(nn.Module):
    cout: int
    stride: int
    expand: int

    @nn.compact
    def __call__(self, x, train: bool):
        bn = lambda: nn.BatchNorm(use_running_average=not train, momentum=0.9)  # noqa: E731
        cin = x.shape[-1]
        h = x
        if self.expand != 1:
            h = nn.relu6(bn()(nn.Conv(cin * self.expand, (1, 1), use_bias=False)(h)))
        h = nn.relu6(bn()(_Depthwise(self.stride)(h)))
        h = bn()(nn.Conv(self.cout, (1, 1), use_bias=False)(h))
        return h + x if (self.stride == 1 and cin == self.cout) else h


class _Backbone(nn.Module):
    width: float = 1.0

    @nn.compact
    def __call__(self, x, train: bool):
        x = nn.Conv(_ch(32, self.width), (3, 3), strides=2, use_bias=False)(x)
        x = nn.relu6(nn.BatchNorm(use_running_average=not train, momentum=0.9)(x))
        for t, c, n, s in STAGES:
            for i in range(n):
                x = _Inverted(_ch(c, self.width), s if i == 0 else 1, t)(x, train)
        x = nn.relu6(nn.Conv(_ch(320, self.width), (1, 1))(x))
        return x


class MobileNetLike(nn.Module):
    """Image ``[B, H, W, 3]`` -> ``[B, n_out]`` (position first, then pretext targets)."""
    n_out: int
    width: float = 1.0

    @nn.compact
    def __call__(self, x, train: bool = False):
        z = _Backbone(self.width)(x, train).mean(axis=(1, 2))
        return nn.Dense(self.n_out)(z)


class AutoencoderPretext(nn.Module):
    """AaP: image -> (position ``[B, 3]``, reconstruction ``[B, H, W, 3]``), bottleneck 128."""
    width: float = 1.0
    latent: int = 128

    @nn.compact
    def __call__(self, x, train: bool = False):
        b, h, w, _ = x.shape
        z = nn.Dense(self.latent)(_Backbone(self.width)(x, train).mean(axis=(1, 2)))
        p = nn.Dense(3)(nn.relu(nn.Dense(64)(nn.relu(nn.Dense(128)(z)))))
        c0 = _ch(64, self.width)
        g = nn.relu(nn.Dense((h // 16) * (w // 16) * c0)(z)).reshape(b, h // 16, w // 16, c0)
        for c in (48, 32, 24):
            g = nn.relu(nn.ConvTranspose(_ch(c, self.width), (4, 4), strides=(2, 2))(g))
        img = nn.sigmoid(nn.ConvTranspose(3, (4, 4), strides=(2, 2))(g))
        return p, img


class FusionNet(nn.Module):
    """SF: (image, audio ``[B, n_audio]``) -> position ``[B, 3]``."""
    width: float = 1.0

    @nn.compact
    def __call__(self, x, audio, train: bool = False):
        zi = _Backbone(self.width)(x, train).mean(axis=(1, 2))
        za = audio
        for n in (64, 64, 64, 64):
            za = nn.relu(nn.Dense(n)(za))
        z = jnp.concatenate([zi, za], axis=-1)
        z = nn.relu(nn.Dense(128)(z))
        z = nn.relu(nn.Dense(64)(z))
        return nn.Dense(3)(z)


class AudioMLP(nn.Module):
    """AO: audio features ``[B, n_audio]`` -> position ``[B, 3]``; 5 dense layers."""
    hidden: int = 136

    @nn.compact
    def __call__(self, audio, train: bool = False):
        z = audio
        for _ in range(4):
            z = nn.relu(nn.Dense(self.hidden)(z))
        return nn.Dense(3)(z)
