"""The acoustics stage's seams: backend registry, typed JAX options, the render driver's
capacity (allocate, overflow, grow), batched layouts, and the tail-model choice."""

import dataclasses

import numpy as np
import pytest

from jaxssl.acoustics import BACKENDS, get_backend, jax_backend, render_layouts
from jaxssl.acoustics import jax_config as jc
from jaxssl.acoustics.backends import cache_settings
from jaxssl.acoustics.jax_tail import TAIL_MODELS, tail_model
from jaxssl.acoustics.settings import DEFAULTS, jax_options, settings_key
from jaxssl.scene import AcousticsSpec, DecayModel, JaxOptions, TailCoherence

FS = 8000
BOX = np.array([[0, 0], [5, 0], [5, 4], [0, 4]], float)
L_ROOM = np.array([[0, 0], [6, 0], [6, 2.5], [2.5, 2.5], [2.5, 5], [0, 5]], float)
MIC = np.array([[1.2, 1.0, 1.3], [1.25, 1.0, 1.3]])
SRC = np.array([[4.0, 1.5, 1.6], [1.0, 3.5, 1.5]])
ISM = {"ism_order": 2, "ray_tracing": False, "air_absorption": False, "rir_max_len_s": 0.1}


def test_backend_registry_and_its_cache_keys():
    assert set(BACKENDS) == {"pyroomacoustics", "jax"}
    assert get_backend("jax").batched and not get_backend("pyroomacoustics").batched
    assert get_backend(get_backend("jax")) is BACKENDS["jax"]
    with pytest.raises(ValueError, match="backend: expected one of"):
        get_backend("gpuRIR")
    # pyroomacoustics' key is the shared part; the JAX key adds its options
    st = {"ism_order": 2, "jax_decay": "2.5d"}
    assert cache_settings(st) == settings_key(st) == {**DEFAULTS, "ism_order": 2}
    jk = cache_settings(st, "jax")
    assert jk == {**DEFAULTS, "ism_order": 2, "jax_decay": "2.5d", "jax_diffraction": False}
    assert type(jk["jax_decay"]) is str  # plain strings in the hashed key


def test_jax_options_typed_checked_once_with_the_key_named():
    o = JaxOptions.from_settings({"jax_decay": "2.5d", "jax_tail_coherence": "independent"})
    assert o.decay is DecayModel.LAYERED and o.tail_coherence is TailCoherence.INDEPENDENT
    assert o == JaxOptions(decay="2.5d", tail_coherence="independent") and hash(o) == hash(
        JaxOptions(decay="2.5d", tail_coherence="independent"))
    assert jax_options(None) == jax_options({}) == JaxOptions() == AcousticsSpec().jax
    spec = AcousticsSpec(jax_decay="fitzroy", jax_diffraction=True)
    assert spec.jax_decay is DecayModel.FITZROY and jax_options(spec) == spec.jax
    assert spec.jax == JaxOptions(decay="fitzroy", diffraction=True)
    for bad, msg in (({"jax_decay": "sabine"}, "acoustics.jax_decay: expected one of"),
                     ({"jax_diffraction": 1}, "acoustics.jax_diffraction: expected true"),
                     ({"jax_tail_coherence": "pink"}, "acoustics.jax_tail_coherence")):
        with pytest.raises(ValueError, match=msg):
            JaxOptions.from_settings(bad, "acoustics")
    with pytest.raises(ValueError, match="^decay: expected one of"):
        JaxOptions().updated(decay="exp")
    with pytest.raises(TypeError, match="no fields"):
        JaxOptions().updated(order=3)
    assert JaxOptions().updated(pra_hybrid=True, decay=None) == JaxOptions(pra_hybrid=True)


def test_render_config_reads_its_options_and_capacity():
    cfg = jc.make_config(fs=FS, order=2, n_walls=4, n_bands=1, n_taps=256, caps=(1, 3, 9),
                         src_caps=(1, 4, 8), decay="eyring", door_coupling=True)
    assert cfg.capacity == jc.Capacity((1, 3, 8), (1, 4, 8), 256, jc.DEFAULT_ARRIVALS)
    assert (cfg.caps, cfg.src_caps, cfg.n_early) == ((1, 3, 8), (1, 4, 8), 256)
    assert cfg.decay == "eyring" and cfg.door_coupling is True and cfg.pra_hybrid is False
    assert cfg.options == JaxOptions(decay="eyring", door_coupling=True)
    assert hash(cfg) == hash(cfg._replace())  # static under jit


def test_tail_model_chosen_once_per_decay_and_rooms():
    names = {(d, c): tail_model(jc.make_config(fs=FS, n_walls=4, n_bands=1, n_taps=64,
                                               decay=d), c).name
             for d in DecayModel for c in (False, True)}
    assert names == {("fitzroy", False): "exponential", ("eyring", False): "exponential",
                     ("directional", False): "directional",
                     ("fitzroy", True): "coupled", ("eyring", True): "coupled",
                     ("directional", True): "coupled-directional",
                     ("2.5d", False): "layered", ("2.5d", True): "layered-coupled"}
    assert {m.name for m in TAIL_MODELS.values()} == set(names.values())
    assert [m.source_free for m in TAIL_MODELS.values()].count(True) == 2  # one volume only


def test_capacity_overflow_grows_and_gives_the_same_rirs():
    """One slot per order overflows; the driver grows the capacity (counting passes) and
    renders again: the RIRs are those of the default capacity, bit for bit."""
    arr = jax_backend.as_arrays(jax_backend.prepare_layout(
        L_ROOM, 2.7, [0.2] * 6, 0.2, 0.2, fs=FS, air_absorption=False))
    cap = jc.allocate_capacity(arr, MIC, SRC, n_walls=6, order=2, caps=(1, 1, 1))
    assert cap == jc.Capacity((1, 1, 1), jc.default_caps(6, 2)[0])
    cfg = jc.make_config(fs=FS, order=2, n_walls=6, n_bands=1, n_taps=800, caps=cap.caps,
                         src_caps=cap.src_caps, tail=False)
    grown = jc.grow_capacity(cap, cfg, arr, MIC, SRC)
    assert all(g >= c for g, c in zip(grown.caps, cfg.caps, strict=True)) and grown.caps[1] > 1
    assert grown.n_early == 2 * cfg.n_early and grown.n_arrivals == 2 * cfg.n_arrivals
    small = jax_backend.render(L_ROOM, 2.7, [0.2] * 6, 0.2, 0.2, MIC, SRC, fs=FS,
                               settings=ISM, caps=(1, 1, 1))
    ref = jax_backend.render(L_ROOM, 2.7, [0.2] * 6, 0.2, 0.2, MIC, SRC, fs=FS, settings=ISM)
    np.testing.assert_array_equal(small, ref)


def test_render_layouts_batches_layouts_and_keeps_its_capacity():
    """Two layouts of one wall count in one call equal ``render`` of each (float32
    round-off; same length policy), and the capacity kept in ``caps_state`` is reused."""
    boxes = [BOX, BOX * [1.2, 1.0]]
    plans = [{"geom": (b, [0.2] * 4, 0.2, 0.2, 2.7), "fs": FS, "mic_xyz": MIC,
              "positions": SRC[:1] if i else SRC, "settings": ISM}
             for i, b in enumerate(boxes)]
    state = {}
    out = render_layouts(plans, caps_state=state)
    cap = state["capacity"]
    assert isinstance(cap, jc.Capacity) and cap.n_early is None
    for p, h in zip(plans, out, strict=True):
        ref = jax_backend.render(p["geom"][0], 2.7, [0.2] * 4, 0.2, 0.2, MIC, p["positions"],
                                 fs=FS, settings=ISM)
        assert h.shape == ref.shape and h.dtype == np.float32
        np.testing.assert_allclose(h, ref, atol=1e-6)
    again = render_layouts(plans, caps_state=state)
    assert state["capacity"] == cap
    for a, b in zip(out, again, strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match=r"plans\[1\]: wall count"):
        render_layouts([plans[0], dict(plans[1], geom=(L_ROOM, [0.2] * 6, 0.2, 0.2, 2.7))])


def test_acoustics_spec_round_trips_with_typed_options():
    spec = AcousticsSpec(jax_decay="2.5d", jax_pra_hybrid=True)
    assert dataclasses.replace(spec, jax_decay="eyring").jax.decay is DecayModel.EYRING
    assert dataclasses.asdict(spec)["jax_decay"] == "2.5d"
