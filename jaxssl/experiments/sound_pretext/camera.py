"""Camera frames of a quadrotor in a textured shoebox lab: pinhole camera and ray casting.

A frame is rendered by casting one ray per pixel from a pinhole camera into a
shoebox room (procedural wall/floor textures, furniture boxes, lighting) and
drawing the quadrotor on top where it is nearer than the scene. Everything is
a pure JAX function of one frame; ``jax.vmap`` renders batches.

Camera frame: ``forward`` along the optical axis, ``right`` horizontal,
``up = right x forward``; image ``u`` grows to the right, ``v`` downwards, the
principal point is the image centre, square pixels, ``fx = (W/2) / tan(hfov/2)``.

References: R. Hartley, A. Zisserman, "Multiple View Geometry in Computer
Vision", Cambridge University Press, 2004 (pinhole model); A. Williams et al.,
"An Efficient and Robust Ray-Box Intersection Algorithm", J. Graphics Tools
10(1), 2005 (slab test).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Camera",
    "Look",
    "Drone",
    "camera_axes",
    "focal_px",
    "project",
    "render_frame",
    "random_look",
    "N_GRATINGS",
    "N_PATCHES",
    "DRONE_ARM_M",
    "DRONE_PROP_M",
    "DRONE_BODY_M",
]

#: Texture components per surface (6 surfaces: x0, x1, y0, y1, floor, ceiling).
N_GRATINGS = 4
#: Rectangular patches per wall (posters, doors, shelves, windows).
N_PATCHES = 6
#: Quadrotor geometry (DJI/Ryze Tello: 98 x 92.5 x 41 mm, 3-inch propellers), metres.
DRONE_ARM_M = 0.042
DRONE_PROP_M = 0.038
DRONE_BODY_M = 0.035


class Camera(NamedTuple):
    """A camera pose. ``pos [3]`` m (room frame), ``yaw``/``pitch`` rad (pitch up > 0)."""
    pos: jax.Array
    yaw: jax.Array
    pitch: jax.Array


class Look(NamedTuple):
    """The appearance of one room on one day (textures, furniture, lights).

    Fields (per room): ``size [3]`` m; ``base [6, 3]`` surface RGB in [0, 1];
    ``grating [6, N_GRATINGS, 6]`` (two spatial frequencies in cycles/m, phase,
    amplitude, hue shift, sharpness) per surface; ``patch [4, N_PATCHES, 7]``
    (centre a, b in m, half sizes in m, RGB) per wall; ``boxes [n_boxes, 9]``
    (min corner xyz, max corner xyz, RGB); ``light [5]`` (ambient gain, sun
    direction azimuth, elevation, strength, colour temperature shift);
    ``atlas [n_tex, T, T, 3]`` background photographs and ``patch_tex [4, N_PATCHES]``
    the photograph shown on each patch (``use_atlas`` 0: patches are plain colours).
    """
    size: jax.Array
    base: jax.Array
    grating: jax.Array
    patch: jax.Array
    boxes: jax.Array
    light: jax.Array
    atlas: jax.Array
    patch_tex: jax.Array
    use_atlas: jax.Array


class Drone(NamedTuple):
    """The quadrotor: ``pos [3]`` m (room frame), ``yaw`` rad, ``tilt [2]`` rad (roll, pitch)."""
    pos: jax.Array
    yaw: jax.Array
    tilt: jax.Array


def focal_px(width: int, hfov_deg: float) -> float:
    """Focal length in pixels of a ``width``-px image with horizontal FOV ``hfov_deg``."""
    return 0.5 * width / float(np.tan(np.deg2rad(hfov_deg) / 2))


def camera_axes(yaw, pitch):
    """``(forward, right, up)`` unit vectors ``[3]`` of a camera with ``yaw``, ``pitch`` (rad)."""
    cp, sp, cy, sy = jnp.cos(pitch), jnp.sin(pitch), jnp.cos(yaw), jnp.sin(yaw)
    fwd = jnp.stack([cp * cy, cp * sy, sp])
    right = jnp.stack([sy, -cy, jnp.zeros_like(sy)])
    up = jnp.cross(right, fwd)
    return fwd, right, up


def project(cam: Camera, point, width: int, height: int, hfov_deg: float):
    """Pinhole projection of a room-frame point.

    Args:
      cam: the camera; point: ``[3]`` m; width, height: px; hfov_deg: horizontal FOV.

    Returns:
      ``(u, v, depth, dist)``: image coordinates (px, origin top-left corner of
      the image, pixel centres at +0.5), depth along the optical axis (m) and
      Euclidean distance from the camera centre (m).
    """
    fwd, right, up = camera_axes(cam.yaw, cam.pitch)
    rel = point - cam.pos
    z = rel @ fwd
    f = focal_px(width, hfov_deg)
    zs = jnp.where(jnp.abs(z) < 1e-6, 1e-6, z)
    u = 0.5 * width + f * (rel @ right) / zs
    v = 0.5 * height - f * (rel @ up) / zs
    return u, v, z, jnp.linalg.norm(rel)


def _rays(cam: Camera, width: int, height: int, hfov_deg: float):
    """Unit ray directions ``[H, W, 3]`` through the pixel centres."""
    fwd, right, up = camera_axes(cam.yaw, cam.pitch)
    f = focal_px(width, hfov_deg)
    xs = (jnp.arange(width) + 0.5 - 0.5 * width) / f
    ys = (jnp.arange(height) + 0.5 - 0.5 * height) / f
    d = fwd + xs[None, :, None] * right - ys[:, None, None] * up
    return d / jnp.linalg.norm(d, axis=-1, keepdims=True)


def _room_hit(o, d, size):
    """Exit distance ``t`` and surface id (0..5: x0, x1, y0, y1, floor, ceiling) of rays."""
    safe = jnp.where(jnp.abs(d) < 1e-9, 1e-9, d)
    t_axis = jnp.where(d > 0, (size - o) / safe, -o / safe)  # [..., 3]
    t_axis = jnp.where(jnp.abs(d) < 1e-9, jnp.inf, t_axis)
    axis = jnp.argmin(t_axis, axis=-1)
    t = jnp.min(t_axis, axis=-1)
    side = jnp.take_along_axis((d > 0).astype(jnp.int32), axis[..., None], -1)[..., 0]
    return t, 2 * axis + side


def _surface_uv(p, surf):
    """In-plane coordinates ``(a, b)`` (m) of a hit point on surface ``surf``."""
    a = jnp.where(surf < 2, p[..., 1], p[..., 0])
    b = jnp.where(surf < 4, p[..., 2], p[..., 1])
    return a, b


def _texture(look: Look, surf, a, b):
    """RGB ``[..., 3]`` of the procedural surface texture at ``(a, b)`` m."""
    base = look.base[surf]  # [..., 3]
    g = look.grating[surf]  # [..., G, 6]
    phase = 2 * jnp.pi * (g[..., 0] * a[..., None] + g[..., 1] * b[..., None]) + g[..., 2]
    wave = jnp.tanh(g[..., 5] * jnp.sin(phase)) * g[..., 3]  # [..., G]
    shade = wave.sum(-1, keepdims=True)
    tint = (wave * g[..., 4]).sum(-1, keepdims=True) * jnp.array([1.0, -0.3, -0.7])
    rgb = base * (1 + shade) + 0.2 * tint
    # posters, doors, shelves: rectangles on the four walls
    wall = jnp.clip(surf, 0, 3)
    pt = look.patch[wall]  # [..., P, 7]
    inside = ((jnp.abs(a[..., None] - pt[..., 0]) < pt[..., 2])
              & (jnp.abs(b[..., None] - pt[..., 1]) < pt[..., 3]) & (surf < 4)[..., None])
    idx = jnp.argmax(inside, axis=-1)
    any_in = inside.any(-1)
    pcol = jnp.take_along_axis(pt[..., 4:7], idx[..., None, None], axis=-2)[..., 0, :]
    # a photograph on the patch: its texel at the hit point's place in the rectangle
    sel = jnp.take_along_axis(pt, idx[..., None, None], axis=-2)[..., 0, :]
    tex = jnp.take_along_axis(look.patch_tex[wall], idx[..., None], axis=-1)[..., 0]
    n_t = look.atlas.shape[1]
    col = jnp.clip(((a - sel[..., 0]) / (2 * sel[..., 2]) + 0.5) * n_t, 0, n_t - 1)
    row = jnp.clip((0.5 - (b - sel[..., 1]) / (2 * sel[..., 3])) * n_t, 0, n_t - 1)
    photo = look.atlas[tex, row.astype(jnp.int32), col.astype(jnp.int32)]
    pcol = jnp.where(look.use_atlas > 0, photo, pcol)
    return jnp.where(any_in[..., None], pcol, rgb)


def _box_hit(o, d, boxes):
    """Nearest entry distance ``[...]`` (inf: none), box index and face axis of rays."""
    safe = jnp.where(jnp.abs(d) < 1e-9, 1e-9, d)[..., None, :]
    lo = (boxes[:, 0:3] - o) / safe
    hi = (boxes[:, 3:6] - o) / safe
    t0, t1 = jnp.minimum(lo, hi), jnp.maximum(lo, hi)
    t_in, t_out = t0.max(-1), t1.min(-1)  # [..., n_boxes]
    hit = (t_out > t_in) & (t_in > 1e-4)  # a box around the camera is not seen
    t = jnp.where(hit, t_in, jnp.inf)
    k = jnp.argmin(t, axis=-1)
    face = jnp.argmax(jnp.take_along_axis(t0, k[..., None, None], -2)[..., 0, :], -1)
    return jnp.min(t, axis=-1), k, face


def _shade(look: Look, normal_axis, rgb, t):
    """Lambert + ambient lighting; ``normal_axis`` 0..2 picks the face normal's axis."""
    amb, az, el, strength, temp = (look.light[i] for i in range(5))
    sun = jnp.stack([jnp.cos(el) * jnp.cos(az), jnp.cos(el) * jnp.sin(az), jnp.sin(el)])
    lam = jnp.abs(jnp.take(sun, normal_axis))
    warm = jnp.array([1.0 + temp, 1.0, 1.0 - temp])
    falloff = 1.0 / (1.0 + 0.04 * t ** 2)
    return rgb * warm * (amb + strength * lam[..., None]) * (0.6 + 0.4 * falloff[..., None])


def _drone_layer(cam: Camera, drone: Drone, width, height, hfov_deg, t_scene):
    """Alpha ``[H, W]`` and RGB ``[H, W, 3]`` of the quadrotor (occluded by nearer scene)."""
    f = focal_px(width, hfov_deg)
    cy, sy = jnp.cos(drone.yaw), jnp.sin(drone.yaw)
    arms = jnp.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]]) * DRONE_ARM_M
    rot = jnp.stack([arms[:, 0] * cy - arms[:, 1] * sy, arms[:, 0] * sy + arms[:, 1] * cy], -1)
    lift = rot @ jnp.stack([jnp.sin(drone.tilt[1]), -jnp.sin(drone.tilt[0])])
    props = drone.pos + jnp.concatenate([rot, lift[:, None] + 0.012], axis=-1)  # [4, 3]
    pts = jnp.concatenate([drone.pos[None], props], axis=0)  # [5, 3]
    u, v, z, dist = jax.vmap(lambda p: project(cam, p, width, height, hfov_deg))(pts)
    zc = jnp.maximum(z, 1e-3)
    # discs seen at an angle: the vertical radius shrinks with the view elevation
    fwd, _, _ = camera_axes(cam.yaw, cam.pitch)
    rel = drone.pos - cam.pos
    flat = 0.35 + 0.65 * jnp.abs(rel[2]) / jnp.maximum(jnp.linalg.norm(rel), 1e-3)
    radius = f * jnp.concatenate([jnp.array([DRONE_BODY_M * 1.3]),
                                  jnp.full(4, DRONE_PROP_M)]) / zc
    col = jnp.array([[0.88, 0.88, 0.86], [0.18, 0.18, 0.2], [0.18, 0.18, 0.2],
                     [0.18, 0.18, 0.2], [0.18, 0.18, 0.2]])
    opac = jnp.array([1.0, 0.75, 0.75, 0.75, 0.75])
    jj = jnp.arange(width) + 0.5
    ii = jnp.arange(height) + 0.5
    du = (jj[None, None, :] - u[:, None, None]) / jnp.maximum(radius, 0.35)[:, None, None]
    dv = (ii[None, :, None] - v[:, None, None]) / (jnp.maximum(radius, 0.35)
                                                    * jnp.where(jnp.arange(5) == 0, 0.55, flat)
                                                    )[:, None, None]
    r = jnp.sqrt(du ** 2 + dv ** 2)
    edge = jnp.maximum(radius, 0.35)[:, None, None]
    cover = jnp.clip((1.0 - r) * edge + 0.5, 0.0, 1.0) * opac[:, None, None]  # [5, H, W]
    cover = cover * (z > 0.05)[:, None, None] * (dist[:, None, None] < t_scene[None])
    # body drawn over the propellers
    order = (1, 2, 3, 4, 0)
    alpha = jnp.zeros((height, width))
    rgb = jnp.zeros((height, width, 3))
    for k in order:
        a = cover[k]
        rgb = rgb * (1 - a[..., None]) + a[..., None] * col[k]
        alpha = alpha + a * (1 - alpha)
    rgb = rgb / jnp.maximum(alpha[..., None], 1e-6)
    return alpha, rgb


def render_frame(key, cam: Camera, drone: Drone, look: Look, *, width: int = 128,
                 height: int = 80, hfov_deg: float = 90.0, noise_std: float = 0.02,
                 exposure=1.0):
    """One RGB camera frame ``[height, width, 3]`` in [0, 1] of the quadrotor in a room.

    Args:
      key: PRNG key (sensor noise).
      cam, drone, look: camera pose, quadrotor pose, room appearance.
      width, height: image size, px (static); hfov_deg: horizontal FOV (static).
      noise_std: Gaussian sensor noise s.d. (0..1 scale); exposure: gain.

    Returns:
      float32 ``[height, width, 3]``.
    """
    d = _rays(cam, width, height, hfov_deg)
    o = cam.pos
    t_room, surf = _room_hit(o, d, look.size)
    p = o + t_room[..., None] * d
    a, b = _surface_uv(p, surf)
    rgb_room = _shade(look, surf // 2, _texture(look, surf, a, b), t_room)
    t_box, k, face = _box_hit(o, d, look.boxes)
    pb = o + jnp.minimum(t_box, 1e3)[..., None] * d
    stripes = 0.85 + 0.15 * jnp.sign(jnp.sin(12.0 * (pb[..., 0] + pb[..., 1]) + pb[..., 2] * 7))
    rgb_box = _shade(look, face, look.boxes[k, 6:9] * stripes[..., None], t_box)
    near_box = t_box < t_room
    rgb = jnp.where(near_box[..., None], rgb_box, rgb_room)
    t_scene = jnp.where(near_box, t_box, t_room)
    # lens vignetting
    jj = (jnp.arange(width) + 0.5) / width - 0.5
    ii = (jnp.arange(height) + 0.5) / height - 0.5
    vign = 1.0 - 0.5 * (jj[None, :] ** 2 + ii[:, None] ** 2)
    rgb = rgb * vign[..., None] * exposure
    alpha, rgb_d = _drone_layer(cam, drone, width, height, hfov_deg, t_scene)
    rgb_d = rgb_d * (0.5 + 0.5 * look.light[0] + 0.3 * look.light[3]) * exposure
    rgb = rgb * (1 - alpha[..., None]) + alpha[..., None] * rgb_d
    rgb = rgb + noise_std * jax.random.normal(key, rgb.shape)
    return jnp.clip(rgb, 0.0, 1.0).astype(jnp.float32)


def random_look(key, size, n_boxes: int = 8, atlas=None) -> Look:
    """A random room appearance (textures, furniture, lights) for a room of ``size [3]`` m.

    Args:
      key: PRNG key; size: ``[3]`` room size (m); n_boxes: furniture boxes (static);
      atlas: optional ``[n_tex, T, T, 3]`` photographs in [0, 1] for the wall patches
        (None: plain-coloured patches).

    Returns:
      :class:`Look`.
    """
    size = jnp.asarray(size, jnp.float32)
    ks = jax.random.split(key, 12)
    base = jax.random.uniform(ks[0], (6, 3), minval=0.15, maxval=0.9)
    gray = jax.random.uniform(ks[1], (6, 1), minval=0.2, maxval=0.85)
    mix = jax.random.uniform(ks[2], (6, 1), minval=0.3, maxval=1.0)
    base = mix * gray + (1 - mix) * base
    freq = jax.random.uniform(ks[3], (6, N_GRATINGS, 2), minval=-6.0, maxval=6.0)
    freq = freq * jax.random.uniform(ks[4], (6, N_GRATINGS, 1), minval=0.1, maxval=1.0)
    rest = jnp.stack([
        jax.random.uniform(ks[5], (6, N_GRATINGS), maxval=2 * jnp.pi),
        jax.random.uniform(ks[6], (6, N_GRATINGS), minval=0.02, maxval=0.25),
        jax.random.uniform(ks[7], (6, N_GRATINGS), minval=-1.0, maxval=1.0),
        jax.random.uniform(ks[8], (6, N_GRATINGS), minval=0.5, maxval=8.0),
    ], axis=-1)
    grating = jnp.concatenate([freq, rest], axis=-1)
    u = jax.random.uniform(ks[9], (4, N_PATCHES, 7))
    wall_len = jnp.array([size[1], size[1], size[0], size[0]])[:, None]
    patch = jnp.stack([u[..., 0] * wall_len, 0.3 + u[..., 1] * (size[2] - 0.6),
                       0.15 + 0.8 * u[..., 2], 0.15 + 0.7 * u[..., 3],
                       u[..., 4], u[..., 5], u[..., 6]], axis=-1)
    ub = jax.random.uniform(ks[10], (n_boxes, 9))
    # furniture (tables, shelves, cabinets) against the walls, leaving the middle free
    side = jnp.floor(ub[:, 5] * 4).astype(jnp.int32)  # 0: x=0, 1: x=Lx, 2: y=0, 3: y=Ly
    depth = 0.3 + 0.6 * ub[:, 0]
    length = 0.4 + 1.4 * ub[:, 1]
    h = 0.4 + 1.6 * ub[:, 2]
    along_x = side >= 2  # boxes on the y walls run along x
    wx = jnp.where(along_x, length, depth)
    wy = jnp.where(along_x, depth, length)
    x0 = jnp.where(along_x, ub[:, 3] * (size[0] - wx), jnp.where(side == 0, 0.0, size[0] - wx))
    y0 = jnp.where(along_x, jnp.where(side == 2, 0.0, size[1] - wy), ub[:, 4] * (size[1] - wy))
    boxes = jnp.stack([x0, y0, jnp.zeros(n_boxes), x0 + wx, y0 + wy, h,
                       0.1 + 0.8 * ub[:, 6], 0.1 + 0.8 * ub[:, 7], 0.1 + 0.8 * ub[:, 8]],
                      axis=-1)
    ul = jax.random.uniform(ks[11], (5,))
    light = jnp.array([0.45 + 0.4 * ul[0], 2 * jnp.pi * ul[1], 0.3 + 1.0 * ul[2],
                       0.2 + 0.4 * ul[3], 0.15 * (ul[4] - 0.5)])
    use = jnp.asarray(0.0 if atlas is None else 1.0)
    atlas = jnp.zeros((1, 2, 2, 3)) if atlas is None else jnp.asarray(atlas, jnp.float32)
    patch_tex = jax.random.randint(jax.random.fold_in(key, 7), (4, N_PATCHES), 0, atlas.shape[0])
    return Look(size=size, base=base, grating=grating, patch=patch, boxes=boxes, light=light,
                atlas=atlas, patch_tex=patch_tex, use_atlas=use)
