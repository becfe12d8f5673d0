"""``jaxssl scene show`` writes a drawing of each built-in scene."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from jaxssl.cli import main  # noqa: E402

SCENES = Path(__file__).resolve().parents[2] / "scenes"


@pytest.mark.parametrize("name", ["test_home", "thesis_lab", "random_homes"])
def test_scene_show_writes_png(tmp_path, name, capsys):
    from skimage import io

    out = tmp_path / f"{name}.png"
    assert main(["scene", "show", str(SCENES / f"{name}.toml"), "--out", str(out),
                 "--dpi", "50"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = io.imread(out)
    assert img.shape[0] > 200 and img.shape[1] > 200
    # coloured rooms, walls and markers: many distinct colours, not a blank canvas
    assert len(np.unique(img.reshape(-1, img.shape[-1]), axis=0)) > 50
    printed = capsys.readouterr().out
    assert "walls" in printed and str(out) in printed


def test_scene_show_errors(tmp_path, capsys):
    assert main(["scene", "show", str(tmp_path / "nope.toml")]) == 2
    assert "scene file not found" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text((SCENES / "test_home.toml").read_text().replace("fs = 16000",
                                                                    "fs = 16000\nfps = 3"))
    assert main(["scene", "show", str(bad)]) == 2
    assert "key 'fps': unknown key" in capsys.readouterr().err


def test_plot_scene_paths(test_home):
    import matplotlib.pyplot as plt

    from jaxssl.scene import plot_scene, shortest_path

    fig, ax = plt.subplots()
    p = shortest_path(test_home.plan.occupancy, test_home.station[:2], test_home.spots[0])
    plot_scene(test_home, ax, paths={"visit": p})
    line = [ln for ln in ax.get_lines() if ln.get_label() == "visit"]
    assert len(line) == 1
    np.testing.assert_array_equal(line[0].get_xydata(), p)
    plt.close(fig)
