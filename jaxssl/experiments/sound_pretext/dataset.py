"""Paired camera frames, stereo audio features and quadrotor positions, split as in the paper.

A session is one flight (one :class:`~.flight.Motion`) in one room on one
day (one :class:`~.camera.Look`). Frame times are ``k / fps``; frames where
the quadrotor projects outside the image (or behind the camera) are dropped.
Training sessions are split in time order into the unlabelled set ``T_u``
(first 70 %), the labelled set ``T_l`` (next 10 %) and the validation set
``V`` (last 20 %); the test set ``Q`` is recorded on another day in another
room (other size, materials, textures and furniture).

References: M. Nava et al., IEEE RA-L 7(2), 2022, Sec. IV-B and Fig. 3.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl.experiments.sound_pretext import audio as au
from jaxssl.experiments.sound_pretext import camera as cm
from jaxssl.experiments.sound_pretext import features as ft
from jaxssl.experiments.sound_pretext import flight as fl

__all__ = ["RoomSpec", "SimConfig", "PairedData", "SPLITS", "simulate", "session_frames",
           "load_backgrounds", "IMAGE_SUFFIXES"]

#: Photograph files read from a background folder.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")

#: Split codes of :attr:`PairedData.split`.
SPLITS = {"T_u": 0, "T_l": 1, "V": 2, "Q": 3}


class RoomSpec(NamedTuple):
    """A lab: ``size (x, y, z)`` m and energy absorption ``(walls, floor, ceiling)``."""
    size: tuple
    absorption: tuple

    def acoustics(self) -> au.RoomAcoustics:
        w, f, c = self.absorption
        alpha = jnp.array([w, w, w, w, f, c], jnp.float32)
        return au.RoomAcoustics(size=jnp.asarray(self.size, jnp.float32),
                                beta=jnp.sqrt(1.0 - alpha))


class SimConfig(NamedTuple):
    """Everything the simulation depends on (hashable; the cache key)."""
    seed: int
    width: int
    height: int
    hfov_deg: float
    fps: float
    train_sessions: int
    frames_per_session: int
    test_sessions: int
    test_frames: int
    split: tuple
    train_room: RoomSpec
    test_room: RoomSpec
    audio: au.AudioParams
    flight: fl.FlightParams
    n_boxes: int = 8
    backgrounds: str = ""


def load_backgrounds(folder, texels: int = 64) -> np.ndarray:
    """Photographs of a folder as wall-patch textures.

    Args:
      folder: a directory of PNG/JPEG images (any size; RGB, grey or RGBA).
      texels: side of the square texture each image is resampled to (nearest texel).

    Returns:
      float32 ``[n_images, texels, texels, 3]`` in [0, 1], in file-name order.

    Raises:
      FileNotFoundError: the folder does not exist; ValueError: it holds no image.
    """
    from pathlib import Path

    import matplotlib.image as mpimg

    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"backgrounds: no such folder {folder}")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ValueError(f"backgrounds: {folder} holds no {'/'.join(IMAGE_SUFFIXES)} image")
    out = []
    for f in files:
        im = np.asarray(mpimg.imread(f), np.float32)
        if im.max() > 1.0:
            im = im / 255.0
        if im.ndim == 2:
            im = np.repeat(im[..., None], 3, axis=-1)
        im = im[..., :3]
        r = (np.arange(texels) * im.shape[0] / texels).astype(int)
        c = (np.arange(texels) * im.shape[1] / texels).astype(int)
        out.append(im[r][:, c])
    return np.stack(out).astype(np.float32)


class PairedData(NamedTuple):
    """The instances ``<I, f, p>`` of every split.

    ``images uint8 [N, H, W, 3]``; ``pos float32 [N, 3]`` (u px, v px, distance m);
    ``band [N, 9]``, ``mono [N, 3]``, ``mel [N, 192]`` audio features; ``split int8 [N]``
    (:data:`SPLITS`); ``session int16 [N]``; ``time float32 [N]`` s.
    """
    images: np.ndarray
    pos: np.ndarray
    band: np.ndarray
    mono: np.ndarray
    mel: np.ndarray
    split: np.ndarray
    session: np.ndarray
    time: np.ndarray


def _geometry(motion, t, room, cfg: SimConfig):
    cam, drone, rpm, speed = fl.state_at(motion, t, room, cfg.flight)
    u, v, z, dist = cm.project(cam, drone.pos, cfg.width, cfg.height, cfg.hfov_deg)
    visible = (z > 0.1) & (u >= 0) & (u < cfg.width) & (v >= 0) & (v < cfg.height)
    return jnp.stack([u, v, dist]), visible


@functools.partial(jax.jit, static_argnames=("cfg",))
def _scan_visible(motion, times, room_size, cfg: SimConfig):
    return jax.vmap(lambda t: _geometry(motion, t, room_size, cfg))(times)


def _frame(key, motion, t, look, room_ac, cfg: SimConfig):
    """Image, position and the three feature sets of one frame."""
    cam, drone, rpm, speed = fl.state_at(motion, t, room_ac.size, cfg.flight)
    ki, ka, ke = jax.random.split(key, 3)
    exposure = jnp.exp(0.15 * jax.random.normal(ke))
    img = cm.render_frame(ki, cam, drone, look, width=cfg.width, height=cfg.height,
                          hfov_deg=cfg.hfov_deg, exposure=exposure)
    win = au.render_window(ka, drone.pos, cam, room_ac, rpm, speed, cfg.audio,
                           cfg.flight.hover_rpm)
    u, v, _, dist = cm.project(cam, drone.pos, cfg.width, cfg.height, cfg.hfov_deg)
    fs = cfg.audio.fs
    return (jnp.round(img * 255).astype(jnp.uint8), jnp.stack([u, v, dist]),
            ft.band_features(win, fs), ft.mono_features(win, fs), ft.mel_features(win, fs))


@functools.partial(jax.jit, static_argnames=("cfg",))
def _frames(keys, motion, times, look, room_ac, cfg: SimConfig):
    return jax.vmap(lambda k, t: _frame(k, motion, t, look, room_ac, cfg))(keys, times)


def session_frames(key, room: RoomSpec, n_frames: int, cfg: SimConfig, *, chunk: int = 64,
                   progress=None, atlas=None):
    """Simulate one session: the first ``n_frames`` frames with the quadrotor in view.

    Args:
      key: PRNG key of the session (motion, appearance, noise).
      room: its lab; n_frames: frames to keep; cfg: :class:`SimConfig`.
      chunk: frames rendered per compiled call; progress: optional callable(n) per chunk;
      atlas: optional background photographs (:func:`load_backgrounds`).

    Returns:
      ``(images, pos, band, mono, mel, times)`` NumPy arrays, ``n_frames`` long.

    Raises:
      RuntimeError: the quadrotor is in view in fewer than ``n_frames`` frames of a
        session ten times as long.
    """
    km, kl, kf = jax.random.split(key, 3)
    motion = fl.random_motion(km)
    room_ac = room.acoustics()
    look = cm.random_look(kl, room_ac.size, cfg.n_boxes, atlas)
    n_raw = int(n_frames * 10)
    times = np.arange(n_raw, dtype=np.float32) / cfg.fps
    _, vis = _scan_visible(motion, jnp.asarray(times), room_ac.size, cfg)
    keep = np.flatnonzero(np.asarray(vis))[:n_frames]
    if keep.size < n_frames:
        raise RuntimeError(f"session: the quadrotor is in view in only {keep.size} of {n_raw} "
                           f"frames, fewer than the {n_frames} asked for")
    t_keep = times[keep]
    out = []
    keys = jax.random.split(kf, n_frames)
    for s in range(0, n_frames, chunk):
        sl = slice(s, min(s + chunk, n_frames))
        tk = np.zeros(chunk, np.float32)
        kk = np.zeros((chunk,) + keys.shape[1:], keys.dtype)
        n = sl.stop - sl.start
        tk[:n] = t_keep[sl]
        kk[:n] = np.asarray(keys[sl])
        res = _frames(jnp.asarray(kk), motion, jnp.asarray(tk), look, room_ac, cfg)
        out.append([np.asarray(r)[:n] for r in res])
        if progress is not None:
            progress(n)
    cols = [np.concatenate([o[i] for o in out]) for i in range(5)]
    return (*cols, t_keep)


def simulate(cfg: SimConfig, progress=None) -> PairedData:
    """All sessions of a configuration: training sessions in the training lab, test
    sessions in the test lab (another day: new appearance draws).

    Args:
      cfg: :class:`SimConfig`; progress: optional callable(n_frames_done).

    Returns:
      :class:`PairedData`.
    """
    atlas = load_backgrounds(cfg.backgrounds) if cfg.backgrounds else None
    root = jax.random.PRNGKey(cfg.seed)
    k_train, k_test = jax.random.split(root)
    parts, splits, sess = [], [], []
    fu, fl_, _ = cfg.split
    for i in range(cfg.train_sessions):
        res = session_frames(jax.random.fold_in(k_train, i), cfg.train_room,
                             cfg.frames_per_session, cfg, progress=progress, atlas=atlas)
        n = cfg.frames_per_session
        n_u, n_l = int(round(fu * n)), int(round(fl_ * n))
        code = np.full(n, SPLITS["V"], np.int8)
        code[:n_u] = SPLITS["T_u"]
        code[n_u:n_u + n_l] = SPLITS["T_l"]
        parts.append(res)
        splits.append(code)
        sess.append(np.full(n, i, np.int16))
    for j in range(cfg.test_sessions):
        res = session_frames(jax.random.fold_in(k_test, j), cfg.test_room, cfg.test_frames, cfg,
                             progress=progress, atlas=atlas)
        parts.append(res)
        splits.append(np.full(cfg.test_frames, SPLITS["Q"], np.int8))
        sess.append(np.full(cfg.test_frames, cfg.train_sessions + j, np.int16))
    cols = [np.concatenate([p[i] for p in parts]) for i in range(6)]
    return PairedData(images=cols[0], pos=cols[1].astype(np.float32),
                      band=cols[2].astype(np.float32), mono=cols[3].astype(np.float32),
                      mel=cols[4].astype(np.float32), split=np.concatenate(splits),
                      session=np.concatenate(sess), time=cols[5].astype(np.float32))
