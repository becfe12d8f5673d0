"""A damaged or swapped RIR cache entry is warned about and re-rendered, never read."""

import shutil

import numpy as np
import pytest

from jaxssl.acoustics.rirs import render_rirs, rir_plan
from tests.data_bank.conftest import small_scene


def test_damaged_and_swapped_rir_entries_are_rerendered(tmp_path):
    scene = small_scene(ray_tracing=False)
    first = render_rirs(scene, jobs=1, cache_dir=tmp_path, progress=False).rirs
    paths = rir_plan(scene, cache_dir=tmp_path)["paths"]
    paths[0].write_bytes(paths[0].read_bytes()[:100])  # truncated
    shutil.copyfile(paths[1], paths[2])  # a valid entry copied over another
    with pytest.warns(UserWarning) as rec:
        again = render_rirs(scene, jobs=1, cache_dir=tmp_path, progress=False).rirs
    said = " ".join(str(w.message) for w in rec)
    assert str(paths[0]) in said and str(paths[2]) in said
    assert not np.array_equal(first[1], first[2])
    np.testing.assert_array_equal(again, first)
