"""Training the arms of the sound-as-pretext study, with the seeds in one ``jax.vmap``.

Every arm minimises eq. (3) of the paper with Adam and L1 losses:
``lambda * L1(p_hat, p)`` on a batch drawn from its labelled set plus (pretext
arms) ``L1(f_hat, f)`` on a batch drawn from ``T_l u T_u``; the learning rate
drops by 10 halfway. All arms take the same number of steps. Targets and audio
features are standardised with the training statistics; positions are
reported back in px and m. One compiled ``lax.scan`` runs a chunk of steps for
all seeds at once (parameters stacked on a leading seed axis).

References: M. Nava et al., IEEE RA-L 7(2), 2022, Sec. III-A and IV-E;
D. P. Kingma, J. Ba, "Adam: A Method for Stochastic Optimization", ICLR 2015.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxssl.experiments.sound_pretext import models as md

__all__ = ["Arm", "ARMS", "TrainConfig", "Standardizer", "train_arm", "predict", "arm_names"]


class Arm(NamedTuple):
    """One row of Fig. 6: ``model`` ('dummy', 'cnn', 'aap', 'sf', 'ao'), the pretext target
    (None, 'band', 'mono', 'mel', 'image'), the fraction of ``T_l`` labelled, and whether
    ``T_u`` is labelled too (UB)."""
    model: str
    pretext: str | None = None
    label_frac: float = 1.0
    all_labels: bool = False


def _arms(fracs=(0.6, 0.3, 0.1)) -> dict[str, Arm]:
    arms = {"Dummy": Arm("dummy"), "B": Arm("cnn"), "AaP": Arm("aap", "image"),
            "SaP-Mono": Arm("cnn", "mono"), "SaP-Mel": Arm("cnn", "mel"),
            "SaP": Arm("cnn", "band")}
    for f in fracs:
        arms[f"SaP-{round(100 * f)}"] = Arm("cnn", "band", f)
    for f in fracs:
        arms[f"B-{round(100 * f)}"] = Arm("cnn", None, f)
    arms.update({"AO": Arm("ao"), "SF": Arm("sf"), "UB": Arm("cnn", None, 1.0, True)})
    return arms


#: The paper's arms (label fractions 60/30/10 %).
ARMS = _arms()


def arm_names(fracs) -> dict[str, Arm]:
    """The arms for label fractions ``fracs`` (each in (0, 1])."""
    return _arms(tuple(fracs))


class TrainConfig(NamedTuple):
    """``steps`` (Adam steps), ``batch`` (per loss), ``lr``, ``lam`` (end-loss weight),
    ``width`` (CNN width multiplier), ``chunk`` (steps per compiled call)."""
    steps: int = 400
    batch: int = 16
    lr: float = 1e-3
    lam: float = 1.0
    width: float = 0.25
    chunk: int = 50


class Standardizer(NamedTuple):
    """``(x - mean) / std`` per column; ``mean``, ``std`` ``[D]``."""
    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, x):
        x = np.asarray(x, np.float64)
        return cls(x.mean(0).astype(np.float32), np.maximum(x.std(0), 1e-6).astype(np.float32))

    def __call__(self, x):
        return (x - self.mean) / self.std

    def inverse(self, z):
        return z * self.std + self.mean


def _model(arm: Arm, cfg: TrainConfig, n_aux: int):
    if arm.model == "cnn":
        return md.MobileNetLike(n_out=3 + n_aux, width=cfg.width)
    if arm.model == "aap":
        return md.AutoencoderPretext(width=cfg.width)
    if arm.model == "sf":
        return md.FusionNet(width=cfg.width)
    if arm.model == "ao":
        return md.AudioMLP()
    raise ValueError(f"arm model: expected one of cnn, aap, sf, ao, got {arm.model!r}")


def _images(images, idx):
    return images[idx].astype(jnp.float32) / 255.0


def _forward(arm: Arm, model, variables, images, audio, idx, train: bool):
    """Model outputs on rows ``idx``; returns ``(out, new_batch_stats)``."""
    mut = ["batch_stats"] if (train and "batch_stats" in variables) else False
    if arm.model == "ao":
        args = (audio[idx],)
    elif arm.model == "sf":
        args = (_images(images, idx), audio[idx])
    else:
        args = (_images(images, idx),)
    res = model.apply(variables, *args, train=train, mutable=mut)
    return res if mut else (res, {})


@functools.lru_cache(maxsize=32)
def _programs(arm: Arm, cfg: TrainConfig, n_aux: int):
    """(init, run_chunk, predict) compiled for one arm's shapes."""
    model = _model(arm, cfg, n_aux)
    sched = optax.piecewise_constant_schedule(cfg.lr, {cfg.steps // 2: 0.1})
    tx = optax.adam(sched)
    pretext = arm.pretext is not None

    def init(key, images, audio):
        v = model.init(key, *_example(arm, images, audio), train=False)
        params = v["params"]
        return params, v.get("batch_stats", {}), tx.init(params)

    def loss_fn(params, bstats, images, audio, targets, aux, il, ip):
        idx = jnp.concatenate([il, ip]) if pretext else il
        out, upd = _forward(arm, model, {"params": params, **({"batch_stats": bstats}
                                                              if bstats else {})},
                            images, audio, idx, True)
        b = il.shape[0]
        if arm.model == "aap":
            p_hat, rec = out
            loss = cfg.lam * jnp.abs(p_hat[:b] - targets[il]).mean()
            loss = loss + jnp.abs(rec[b:] - _images(images, ip)).mean()
        else:
            loss = cfg.lam * jnp.abs(out[:b, :3] - targets[il]).mean()
            if pretext:
                loss = loss + jnp.abs(out[b:, 3:] - aux[ip]).mean()
        return loss, upd.get("batch_stats", bstats)

    def one_seed(state, keys, images, audio, targets, aux, lab, n_lab, pre, n_pre):
        def step(carry, key):
            params, bstats, opt = carry
            kl, kp = jax.random.split(key)
            il = lab[jax.random.randint(kl, (cfg.batch,), 0, n_lab)]
            ip = pre[jax.random.randint(kp, (cfg.batch,), 0, n_pre)]
            (loss, bstats), g = jax.value_and_grad(loss_fn, has_aux=True)(
                params, bstats, images, audio, targets, aux, il, ip)
            upd, opt = tx.update(g, opt, params)
            return (optax.apply_updates(params, upd), bstats, opt), loss
        return jax.lax.scan(step, state, keys)

    run = jax.jit(jax.vmap(one_seed, in_axes=(0, 0) + (None,) * 8))

    def pred(state, images, audio, idx):
        params, bstats, _ = state
        out, _ = _forward(arm, model, {"params": params, **({"batch_stats": bstats}
                                                            if bstats else {})},
                          images, audio, idx, False)
        return out[0] if arm.model == "aap" else out[:, :3]

    predict_fn = jax.jit(jax.vmap(pred, in_axes=(0, None, None, None)))
    # init runs op by op: compiling the whole vmapped init costs minutes on a small CPU
    return jax.vmap(init, in_axes=(0, None, None)), run, predict_fn


def _example(arm: Arm, images, audio):
    x = _images(images, jnp.arange(2))
    if arm.model == "ao":
        return (audio[:2],)
    if arm.model == "sf":
        return (x, audio[:2])
    return (x,)


def _shape_of(arm: Arm) -> Arm:
    """The part of an arm the compiled programs depend on (label sets are data)."""
    return arm._replace(label_frac=1.0, all_labels=False)


def _pad(idx, n):
    out = np.zeros(n, np.int32)
    out[:idx.size] = idx
    return jnp.asarray(out), int(idx.size)


def train_arm(keys, arm: Arm, cfg: TrainConfig, images, targets, audio, aux, lab_idx, pre_idx,
              progress=None):
    """Train one arm for every seed.

    Args:
      keys: ``[S, 2]`` PRNG keys (one per seed: init and batch draws).
      arm: :class:`Arm`; cfg: :class:`TrainConfig`.
      images: uint8 ``[N, H, W, 3]`` (device array); targets: ``[N, 3]`` standardised
        positions (rows outside ``lab_idx`` are never read); audio: ``[N, 9]``
        standardised model input (AO, SF); aux: ``[N, n_aux]`` standardised pretext
        targets (``n_aux = 0`` without a feature pretext).
      lab_idx, pre_idx: int rows of the labelled set and of the pretext set.
      progress: optional callable(steps_done) per chunk.

    Returns:
      ``(state, losses [S, steps])`` with ``state`` stacked over seeds.
    """
    n_aux = int(aux.shape[1]) if arm.pretext not in (None, "image") else 0
    init, run, _ = _programs(_shape_of(arm), cfg, n_aux)
    k_init, k_steps = jax.vmap(jax.random.split, out_axes=1)(keys)
    state = init(k_init, images, audio)
    n = int(images.shape[0])  # one padded length for every arm: one program per shape
    lab, n_lab = _pad(np.asarray(lab_idx), n)
    pre, n_pre = _pad(np.asarray(pre_idx if pre_idx.size else lab_idx), n)
    losses = []
    step_keys = jax.vmap(lambda k: jax.random.split(k, cfg.steps))(k_steps)
    for s in range(0, cfg.steps, cfg.chunk):
        ks = step_keys[:, s:s + cfg.chunk]  # cfg.chunk divides cfg.steps: one program
        state, loss = run(state, ks, images, audio, targets, aux, lab, n_lab, pre, n_pre)
        losses.append(np.asarray(loss))
        if progress is not None:
            progress(ks.shape[1])
    return state, np.concatenate(losses, axis=1)


def predict(state, arm: Arm, cfg: TrainConfig, images, audio, idx, n_aux: int, *,
            batch: int = 128):
    """Standardised position predictions ``[S, len(idx), 3]`` of a trained arm."""
    _, _, pred = _programs(_shape_of(arm), cfg,
                           n_aux if arm.pretext not in (None, "image") else 0)
    idx = np.asarray(idx)
    out = []
    for s in range(0, idx.size, batch):
        chunk = idx[s:s + batch]
        pad = np.zeros(batch, np.int32)
        pad[:chunk.size] = chunk
        out.append(np.asarray(pred(state, images, audio, jnp.asarray(pad)))[:, :chunk.size])
    return np.concatenate(out, axis=1)
