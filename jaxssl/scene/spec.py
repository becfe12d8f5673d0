"""Scene spec types: frozen dataclasses of plain Python values.

Everything here is immutable and built from floats, ints, strings and tuples,
so ``jaxssl.cache.hash_key(spec)`` gives a stable cache key and two specs
compare equal exactly when they describe the same scene.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

__all__ = [
    "Material",
    "RoomMaterials",
    "Room",
    "Door",
    "Furniture",
    "ArraySpec",
    "SpeechSpec",
    "NoiseSpec",
    "AcousticsSpec",
    "DecayModel",
    "TailCoherence",
    "JaxOptions",
    "SegmentationSpec",
    "SceneError",
]


class SceneError(ValueError):
    """A scene spec is invalid; the message names the file, the key and the reason."""


@dataclasses.dataclass(frozen=True)
class Material:
    """One surface material: a pyroomacoustics database name, or numbers.

    Attributes:
      name: pyroomacoustics material name (``pra.materials_data``), e.g. ``"brickwork"``;
        ``None`` when ``absorption`` is given.
      absorption: energy absorption coefficient(s): one value (flat) or one per band.
      center_freqs: band centre frequencies in Hz when ``absorption`` has several values.
      scattering: scattering coefficient(s) in [0, 1] (one value or per band).

    References: pyroomacoustics ``Material(energy_absorption, scattering)``.
    """

    name: str | None = None
    absorption: tuple[float, ...] | None = None
    center_freqs: tuple[float, ...] | None = None
    scattering: float | tuple[float, ...] = 0.0

    def to_pyroomacoustics(self):
        """The equivalent ``pyroomacoustics.Material``."""
        import pyroomacoustics as pra

        def bands(v, freqs):
            if isinstance(v, tuple):
                if len(v) == 1:
                    return float(v[0])
                d = {"coeffs": list(v)}
                if freqs is not None:
                    d["center_freqs"] = list(freqs)
                return d
            return float(v)

        absorption = self.name if self.name is not None else bands(self.absorption,
                                                                    self.center_freqs)
        return pra.Material(absorption, bands(self.scattering, self.center_freqs))

    def mean_absorption(self) -> float:
        """Band-averaged energy absorption (database materials over their own bands)."""
        if self.name is not None:
            import pyroomacoustics as pra

            return float(np.mean(pra.Material(self.name).absorption_coeffs))
        return float(np.mean(self.absorption))


@dataclasses.dataclass(frozen=True)
class RoomMaterials:
    """The wall, floor and ceiling materials of one room."""

    wall: Material
    floor: Material
    ceiling: Material


@dataclasses.dataclass(frozen=True)
class Room:
    """One room of a floor plan.

    Attributes:
      name: unique room name.
      corners: polygon corners ``((x, y), ...)`` in metres, counter-clockwise. Polygon plans:
        the wall centre-lines; map plans: the outline of the segment.
      materials: the room's surfaces.
    """

    name: str
    corners: tuple[tuple[float, float], ...]
    materials: RoomMaterials

    @property
    def polygon(self) -> np.ndarray:
        """float64 ``[k, 2]`` corners in metres."""
        return np.asarray(self.corners, dtype=np.float64).reshape(-1, 2)


@dataclasses.dataclass(frozen=True)
class Door:
    """A door opening in the wall shared by two rooms.

    Attributes:
      p0, p1: the jamb endpoints on the wall centre-line, metres.
      rooms: ``(a, b)`` indices into ``plan.rooms`` of the two rooms it joins.
    """

    p0: tuple[float, float]
    p1: tuple[float, float]
    rooms: tuple[int, int]

    @property
    def width(self) -> float:
        """Opening width in metres."""
        return math.dist(self.p0, self.p1)

    @property
    def center(self) -> tuple[float, float]:
        return ((self.p0[0] + self.p1[0]) / 2.0, (self.p0[1] + self.p1[1]) / 2.0)


@dataclasses.dataclass(frozen=True)
class Furniture:
    """An axis-aligned box obstacle standing on the floor (blocks the robot's path).

    Acoustic backends that take a single polygon room ignore furniture.

    Attributes:
      room: index into ``plan.rooms``.
      box: ``(x0, y0, x1, y1)`` metres, ``x0 < x1``, ``y0 < y1``.
      height: metres.
    """

    room: int
    box: tuple[float, float, float, float]
    height: float = 0.8


@dataclasses.dataclass(frozen=True)
class ArraySpec:
    """The robot's microphone array.

    Attributes:
      kind: ``"uca"`` (uniform circular) or ``"ula"`` (uniform linear).
      n_mics: number of microphones.
      radius: UCA radius in metres (ignored for ULA).
      spacing: ULA mic spacing in metres (ignored for UCA).
      height: array height above the floor in metres.
      heading: array rotation relative to the robot's yaw (radians, CCW); the array's
        world heading is ``station yaw + heading``.
    """

    kind: str = "uca"
    n_mics: int = 16
    radius: float = 0.09
    spacing: float = 0.05
    height: float = 0.5
    heading: float = 0.0


@dataclasses.dataclass(frozen=True)
class SpeechSpec:
    """The user's wake-word source (rendered by ``jaxssl.scene.sources``).

    Attributes:
      source: ``"arctic"`` (the CMU ARCTIC clips in ``scenes/speech/``), ``"synthetic"``
        (the synthetic wake-word generator) or a directory of wav files (absolute, or
        relative to the scene file).
      segment_s: length of the speech segment cut after the VAD onset, seconds.
      level_db: ``(lo, hi)`` range of the per-sample source level in dB (uniform).
      vad_aggressiveness: WebRTC VAD mode 0..3.
      vad_frame_ms: VAD frame length in ms (10, 20 or 30).
      clip: one file name in the clip folder that every sample uses (a fixed wake word
        said by one user, as in the thesis); ``""`` = draw a clip per sample.
      excerpt: where the excerpt starts inside the clip: ``"first"`` (the clip's first
        speech onset: the same word every time) or ``"random"`` (a random onset).
      fallback: what a clip folder with no usable clip gives: ``"error"`` (a message naming
        each file and why) or ``"synthetic"`` (the synthetic wake word, with a warning).
        A pinned ``clip`` that cannot be used is always an error.
    """

    source: str = "synthetic"
    segment_s: float = 0.5
    level_db: tuple[float, float] = (-6.0, 0.0)
    vad_aggressiveness: int = 3
    vad_frame_ms: int = 20
    clip: str = ""
    excerpt: str = "random"
    fallback: str = "error"


@dataclasses.dataclass(frozen=True)
class NoiseSpec:
    """Additive noise at the array (rendered by ``jaxssl.scene.noise``).

    Attributes:
      kind: ``"diffuse"`` (3-D diffuse field, sinc(kd) coherence) or ``"none"``.
      snr_db: speech-to-diffuse-noise ratio at the array in dB.
      sensor_noise_db: white, independent sensor noise level relative to the speech
        power at the array, in dB (e.g. -60).
      draws: noise generator, ``"numpy"`` (host NumPy normals, STFT-domain mixing; every
        backend) or ``"counter"`` (one keyed counter-based pass on the device, the same
        statistics, other draws, ~2x cheaper; JAX backend only):
        :func:`jaxssl.data.mixing.mix_batch`.
    """

    kind: str = "diffuse"
    snr_db: float = 20.0
    sensor_noise_db: float = -60.0
    draws: str = "numpy"


class DecayModel(enum.StrEnum):
    """Late-tail decay model of the JAX backend (``acoustics.jax_decay``).

    ``DIRECTIONAL`` (default): direction-averaged, non-exponential
    (``jax_decay.directional_density``; with coupled rooms, direction-resolved rooms);
    ``FITZROY`` / ``EYRING``: single exponentials (``jax_decay.decay_rates``; per room with
    coupled rooms); ``LAYERED`` (``"2.5d"``): exact floor/ceiling image sum times the
    in-plane direction-resolved (coupled) rooms (``jax_decay.layered_density``).
    Members compare equal to their strings (``DecayModel.LAYERED == "2.5d"``).
    """

    DIRECTIONAL = "directional"
    FITZROY = "fitzroy"
    EYRING = "eyring"
    LAYERED = "2.5d"


class TailCoherence(enum.StrEnum):
    """Inter-mic coherence of the JAX backend's diffuse tail (``acoustics.jax_tail_coherence``).

    ``DIFFUSE`` (default): the diffuse-field ``sinc(k d)`` between mics; ``INDEPENDENT``:
    one independent noise per mic, as pyroomacoustics 0.10.1 draws each (mic, source) tail.
    """

    DIFFUSE = "diffuse"
    INDEPENDENT = "independent"


def _choice(enum_cls, value, key):
    try:
        return enum_cls(value)
    except ValueError:
        raise ValueError(f"{key}: expected one of {[m.value for m in enum_cls]}, "
                         f"got {value!r}") from None


def _flag(value, key) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{key}: expected true or false, got {value!r}")
    return bool(value)


@dataclasses.dataclass(frozen=True)
class JaxOptions:
    """The JAX backend's options, typed and validated (defaults here, and only here).

    Built from the flat ``jax_*`` keys of an ``[acoustics]`` table, an
    :class:`AcousticsSpec` or a dict by :meth:`from_settings`, which checks every value once
    and names the key in its errors. Hashable, so it is a static argument of the jitted
    kernels.

    Attributes:
      decay: :class:`DecayModel` of the late tail.
      diffraction: add the Maekawa-attenuated path around door jambs for pairs without a
        direct path (pyroomacoustics has no diffraction).
      pra_hybrid: the tail follows pyroomacoustics 0.10.1's hybrid bookkeeping (ray-traced
        paths from the ``ism_order``-th reflection on, its synthesis gain at ``t + t0``).
      door_coupling: coupled rooms only: the array hears, and the source emits into, the
        rooms it sees through the doors (door solid angles).
      tail_coherence: :class:`TailCoherence` of the tail noise between mics.
    """

    decay: DecayModel = DecayModel.DIRECTIONAL
    diffraction: bool = False
    pra_hybrid: bool = False
    door_coupling: bool = False
    tail_coherence: TailCoherence = TailCoherence.DIFFUSE

    #: Settings keys of the fields (``acoustics.<key>`` in a scene file).
    KEYS = {"decay": "jax_decay", "diffraction": "jax_diffraction",
            "pra_hybrid": "jax_pra_hybrid", "door_coupling": "jax_door_coupling",
            "tail_coherence": "jax_tail_coherence"}

    def __post_init__(self):
        names = {f: f"JaxOptions.{f}" for f in self.KEYS}
        for f, v in _parse_options({f: getattr(self, f) for f in self.KEYS}, names).items():
            object.__setattr__(self, f, v)

    def updated(self, **fields) -> JaxOptions:
        """A copy with the fields given and not None replaced; errors name the field."""
        fields = {f: v for f, v in fields.items() if v is not None}
        unknown = set(fields) - set(self.KEYS)
        if unknown:
            raise TypeError(f"JaxOptions has no fields {sorted(unknown)}")
        return dataclasses.replace(self, **_parse_options(fields, {f: f for f in fields}))

    @classmethod
    def from_settings(cls, settings, where: str = "settings") -> JaxOptions:
        """The options of an :class:`AcousticsSpec`, a dict or ``None`` (absent keys take
        the defaults); errors name ``<where>.<key>`` (e.g. ``acoustics.jax_decay``)."""
        if isinstance(settings, cls):
            return settings
        if isinstance(settings, AcousticsSpec):
            return settings.jax
        out = {}
        for f, key in cls.KEYS.items():
            v = settings.get(key) if isinstance(settings, dict) else \
                getattr(settings, key, None)
            if v is not None:
                out[f] = v
        return cls(**_parse_options(out, {f: f"{where}.{k}" for f, k in cls.KEYS.items()}))


def _parse_options(values: dict, names: dict) -> dict:
    """``values`` (a subset of :class:`JaxOptions`' fields) checked and typed; errors name
    ``names[field]``."""
    out = {}
    for f, v in values.items():
        if f == "decay":
            out[f] = _choice(DecayModel, v, names[f])
        elif f == "tail_coherence":
            out[f] = _choice(TailCoherence, v, names[f])
        else:
            out[f] = _flag(v, names[f])
    return out


_JAX_DEFAULTS = JaxOptions()


@dataclasses.dataclass(frozen=True)
class AcousticsSpec:
    """Settings of the acoustic (RIR) backend (the ``[acoustics]`` table of a scene).

    Attributes:
      backend: ``"pyroomacoustics"`` or ``"jax"``.
      ism_order: image-source order (hybrid with ray tracing when ``ray_tracing``).
      ray_tracing: enable pyroomacoustics' hybrid ray tracer (the JAX backend: its tail).
      n_rays: number of rays (``None`` = pyroomacoustics' default).
      air_absorption: enable air absorption.
      max_walls: upper bound on the number of walls of the acoustic polygon.
      rir_max_len_s: RIRs are truncated to this length in seconds.
      jax_decay, jax_diffraction, jax_pra_hybrid, jax_door_coupling, jax_tail_coherence: the
        ``"jax"`` backend's options (:class:`JaxOptions`, typed as :attr:`jax`; ignored by
        pyroomacoustics). ``jax_decay`` is part of the JAX RIR / bank cache keys; the
        others only when not at their defaults. Measured effects (BENCHMARKS.md):
        ``jax_pra_hybrid`` gives a closer line-of-sight DRR (73 % vs 27 % within 2 dB of
        converged pyroomacoustics) and +1.3 dB late level for occluded sources;
        ``jax_door_coupling`` is meant with ``jax_pra_hybrid``; ``jax_tail_coherence =
        "independent"`` matches pyroomacoustics' GCC-PHAT features and first-hit rates.
      draw: acoustic realisation (both backends; default 0): draw ``d`` re-seeds
        pyroomacoustics' ray tracer and tail (``seed + d * DRAW_STRIDE``) and the JAX
        tail noise (``PRNGKey(d)``); geometry, positions, speech and noise stay the same.
        Several draws give the recording-to-recording spread that an ordering bootstrap
        on one set of recordings cannot see (paper_figures/fig_backends_downstream.py).
        Part of the RIR / bank cache keys only when not 0.
    """

    backend: str = "pyroomacoustics"
    ism_order: int = 3
    ray_tracing: bool = True
    n_rays: int | None = 10000
    air_absorption: bool = True
    max_walls: int = 40
    rir_max_len_s: float = 0.5
    jax_decay: DecayModel = _JAX_DEFAULTS.decay
    jax_pra_hybrid: bool = _JAX_DEFAULTS.pra_hybrid
    jax_door_coupling: bool = _JAX_DEFAULTS.door_coupling
    jax_tail_coherence: TailCoherence = _JAX_DEFAULTS.tail_coherence
    draw: int = 0
    jax_diffraction: bool = _JAX_DEFAULTS.diffraction

    def __post_init__(self):
        opts = JaxOptions.from_settings(self.__dict__, "acoustics")
        for f, key in JaxOptions.KEYS.items():  # the typed values (enums, bools)
            object.__setattr__(self, key, getattr(opts, f))
        if isinstance(self.draw, bool) or not isinstance(self.draw, int) or self.draw < 0:
            raise ValueError(f"acoustics.draw: expected an integer >= 0, got {self.draw!r}")

    @property
    def jax(self) -> JaxOptions:
        """The JAX backend's options as one :class:`JaxOptions`."""
        return JaxOptions(**{f: getattr(self, key) for f, key in JaxOptions.KEYS.items()})


@dataclasses.dataclass(frozen=True)
class SegmentationSpec:
    """Parameters of the distance-transform room segmentation (metres).

    Attributes:
      min_area, max_area: a thresholded segment is a valid room when its area (m^2) lies in
        ``[min_area, max_area]``.
      thresholds: ``(start, stop, step)`` of the distance-transform threshold sweep, metres.

    References: Bormann et al., "Room Segmentation: Survey, Implementation, and Analysis",
    ICRA 2016 (ipa_room_segmentation, distance segmentation).
    """

    min_area: float = 2.0
    max_area: float = 200.0
    thresholds: tuple[float, float, float] = (0.1, 3.0, 0.05)
