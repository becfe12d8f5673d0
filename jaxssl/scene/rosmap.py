"""ROS ``map_server`` maps (``.yaml`` + ``.pgm``) as occupancy grids."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np

from jaxssl.scene.grid import Occupancy

__all__ = ["load_ros_map", "read_pgm"]


def read_pgm(path) -> np.ndarray:
    """uint8/uint16 ``[rows, cols]`` image of a binary (P5) or ASCII (P2) PGM file, top row first."""
    path = Path(path)
    data = path.read_bytes()
    tokens: list[bytes] = []
    pos = 0
    # header: magic, width, height, maxval, separated by whitespace, '#' comments allowed
    while len(tokens) < 4:
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            while pos < len(data) and data[pos:pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < len(data) and not data[pos:pos + 1].isspace():
            pos += 1
        tokens.append(data[start:pos])
    magic, w, h, maxval = tokens[0], int(tokens[1]), int(tokens[2]), int(tokens[3])
    if magic == b"P5":
        pos += 1  # the single whitespace byte after maxval
        dtype = np.uint8 if maxval < 256 else np.dtype(">u2")
        n = w * h * np.dtype(dtype).itemsize
        if len(data) - pos < n:
            raise ValueError(f"{path}: truncated PGM data ({len(data) - pos} of {n} bytes)")
        img = np.frombuffer(data[pos:pos + n], dtype=dtype).reshape(h, w)
    elif magic == b"P2":
        img = np.array(data[pos:].split(), dtype=np.int64)[: w * h].reshape(h, w)
    else:
        raise ValueError(f"{path}: not a PGM file (magic {magic!r})")
    return img.astype(np.uint8 if maxval < 256 else np.uint16)


def _parse_yaml(text: str, path: Path) -> dict:
    """The flat ``key: value`` subset of YAML used by map_server files."""
    out = {}
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        if ":" not in line:
            raise ValueError(f"{path}: line {n}: expected 'key: value', got {line!r}")
        key, value = (s.strip() for s in line.split(":", 1))
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key] = value.strip("'\"")
    return out


def load_ros_map(yaml_path) -> Occupancy:
    """Load a ROS map_server map as an :class:`Occupancy` grid.

    Each pixel's occupancy probability is ``p = (255 - v) / 255`` (``v / 255`` when
    ``negate`` is 1); ``p > occupied_thresh`` is occupied, ``p < free_thresh`` free and
    anything else unknown. Unknown cells are not free. The image's top row is the map's
    largest y, so rows are flipped to the grid convention (row index grows with y).

    Args:
      yaml_path: the ``.yaml`` file; its ``image`` is relative to it.

    Returns:
      ``Occupancy`` with ``free`` and ``known`` (= free or occupied) masks, the map's
      resolution and ``origin[:2]``.

    References: ROS ``map_server`` map format (wiki.ros.org/map_server).
    """
    yaml_path = Path(yaml_path)
    if not yaml_path.is_file():
        raise FileNotFoundError(f"{yaml_path}: map file not found")
    meta = _parse_yaml(yaml_path.read_text(), yaml_path)
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise ValueError(f"{yaml_path}: missing key '{key}'")
    image = yaml_path.parent / str(meta["image"])
    if not image.is_file():
        raise FileNotFoundError(f"{yaml_path}: key 'image': map image {image} not found")
    mode = meta.get("mode", "trinary")
    if mode not in ("trinary", "scale"):
        raise ValueError(f"{yaml_path}: key 'mode': expected 'trinary' or 'scale' (raw maps are "
                         f"not supported), got {mode!r}")
    if image.suffix.lower() in (".pgm", ".pnm"):
        img = read_pgm(image)
    else:
        from skimage import io

        img = io.imread(image)
        if img.ndim == 3:
            img = img[..., :3].mean(axis=-1)
    img = np.asarray(img, dtype=np.float64)
    maxval = 255.0 if img.max() <= 255 else 65535.0
    negate = int(meta.get("negate", 0))
    # trinary and scale modes classify free/occupied cells with the same thresholds
    p = img / maxval if negate else (maxval - img) / maxval
    occupied = p > float(meta.get("occupied_thresh", 0.65))
    free = p < float(meta.get("free_thresh", 0.196))
    origin = meta["origin"]
    if not isinstance(origin, (list, tuple)) or len(origin) < 2:
        raise ValueError(f"{yaml_path}: key 'origin': expected [x, y, yaw], got {origin!r}")
    if len(origin) > 2 and float(origin[2]) != 0.0:
        raise ValueError(f"{yaml_path}: key 'origin': rotated maps (yaw != 0) are not supported")
    return Occupancy(free=np.ascontiguousarray(free[::-1]),
                     resolution=float(meta["resolution"]),
                     origin=(float(origin[0]), float(origin[1])),
                     known=np.ascontiguousarray((free | occupied)[::-1]))
