"""Figures are written atomically (``cache.save_figure``): a valid file or the old one,
never a truncated one under the final name, and no temporary left behind."""

import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.image  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from jaxssl import cache  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
ROOT = Path(__file__).resolve().parents[2]


def _fig():
    fig, ax = plt.subplots(figsize=(2, 1.5))
    ax.plot([0, 1, 2], [0, 1, 0], "r-")
    return fig


def test_png_and_pdf_are_valid_and_leave_no_temporary(tmp_path):
    fig = _fig()
    png = cache.save_figure(fig, tmp_path / "a.png", dpi=50)
    pdf = cache.save_figure(fig, tmp_path / "sub" / "b.PDF")  # folder created, any case
    plt.close(fig)
    assert png == tmp_path / "a.png"
    data = png.read_bytes()
    assert data.startswith(PNG_MAGIC) and data.rstrip().endswith(b"IEND\xaeB`\x82")
    img = matplotlib.image.imread(png)
    assert img.shape[:2] == (75, 100)  # 2 x 1.5 in at 50 dpi
    assert np.any(img[..., 0] > 0.9 * img[..., 1])  # the red line is drawn
    assert pdf.read_bytes().startswith(b"%PDF-") and b"%%EOF" in pdf.read_bytes()[-32:]
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.png", "b.PDF", "sub"]


def test_format_keyword_wins_over_the_suffix(tmp_path):
    fig = _fig()
    p = cache.save_figure(fig, tmp_path / "plot.out", format="png")
    plt.close(fig)
    assert p.read_bytes().startswith(PNG_MAGIC)


def test_failing_savefig_leaves_the_old_file_untouched(tmp_path, monkeypatch):
    path = tmp_path / "fig.png"
    old = cache.save_figure(_fig(), path, dpi=20).read_bytes()
    fig = _fig()

    def dies_mid_write(fname, **kw):  # half a PNG written, then an error (a kill, a bug)
        fname.write(PNG_MAGIC + b"\0" * 100)
        raise RuntimeError("renderer failed")

    monkeypatch.setattr(fig, "savefig", dies_mid_write)
    with pytest.raises(RuntimeError, match="renderer failed"):
        cache.save_figure(fig, path, dpi=20)
    plt.close(fig)
    assert path.read_bytes() == old
    assert [p.name for p in tmp_path.iterdir()] == ["fig.png"]


def test_unknown_format_is_refused_before_anything_is_written(tmp_path):
    fig = _fig()
    with pytest.raises(ValueError, match="xyz"):
        cache.save_figure(fig, tmp_path / "f.xyz")
    plt.close(fig)
    assert list(tmp_path.iterdir()) == []


def test_eval_plots_save_goes_through_the_atomic_writer(tmp_path, monkeypatch):
    from jaxssl.eval import plots

    seen = []
    real = cache.save_figure
    monkeypatch.setattr(cache, "save_figure", lambda fig, p, **kw: seen.append(p) or real(
        fig, p, **kw))
    out = plots.save(_fig(), tmp_path / "x.png", dpi=30)
    assert seen == [tmp_path / "x.png"] and Path(out).read_bytes().startswith(PNG_MAGIC)


def test_every_savefig_of_the_package_goes_through_save_figure():
    """No module writes a figure file directly (only ``cache.save_figure`` calls savefig)."""
    direct = []
    for p in sorted((ROOT / "jaxssl").rglob("*.py")):
        if p.name == "cache.py" and p.parent.name == "jaxssl":
            continue
        for n, line in enumerate(p.read_text().splitlines(), 1):
            if re.search(r"\.savefig\(", line):
                direct.append(f"{p.relative_to(ROOT)}:{n}")
    assert direct == []
