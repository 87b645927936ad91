"""PNG figures: valid files of the asked size, written atomically, bad input refused exactly."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from conftest import contour_path
from PIL import Image

from mjredund import figures
from mjredund.errors import MjRedundError, ParameterError

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"




@pytest.fixture(scope="module")
def paths(arm) -> dict[str, np.ndarray]:
    """Two smooth joint paths along the contour, differently far from the obstacle."""
    return {"near": contour_path(arm, 40, 1e-5), "far": contour_path(arm, 30, 3e-4)}




def png_size(path) -> tuple[int, int]:
    """(width, height) from the IHDR chunk, after checking the signature."""
    head = path.read_bytes()[:24]
    assert head[:8] == PNG_SIGNATURE and head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


def pixels_of(image: np.ndarray, rgb, tol: int = 40) -> int:
    """How many pixels are within ``tol`` of colour ``rgb`` (0–1 floats) on every channel."""
    want = np.round(np.asarray(rgb[:3]) * 255)
    return int(np.all(np.abs(image.astype(int) - want) <= tol, axis=-1).sum())


def decoded(path) -> np.ndarray:
    with Image.open(path) as im:
        im.load()  # decodes every chunk: a truncated file fails here
        return np.asarray(im.convert("RGB"))


def test_arm_sequence_is_a_png_of_the_asked_size(arm, paths, tmp_path):
    path = figures.plot_arm_sequence(arm, paths["near"], tmp_path / "seq.png", title="near", every=5)
    assert path == tmp_path / "seq.png"
    assert png_size(path) == figures.SEQUENCE_SIZE
    pixels = decoded(path)
    assert pixels.shape == (figures.SEQUENCE_SIZE[1], figures.SEQUENCE_SIZE[0], 3)
    # The tool path (magenta) and the obstacle (grey) are drawn: a blank or axes-only plot has neither.
    assert pixels_of(pixels, (0.8, 0.1, 0.6)) > 100
    assert pixels_of(pixels, (0.6, 0.6, 0.6), tol=8) > 300
    small = figures.plot_arm_sequence(arm, paths["far"], tmp_path / "small.png", title="far",
                                      size=(400, 300))
    assert png_size(small) == (400, 300)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq.png", "small.png"]


def test_more_configurations_draw_more_ink(arm, paths, tmp_path):
    sparse = decoded(figures.plot_arm_sequence(arm, paths["near"], tmp_path / "a.png", title="",
                                               every=40))
    dense = decoded(figures.plot_arm_sequence(arm, paths["near"], tmp_path / "b.png", title="",
                                              every=2))
    ink = [np.sum(im.mean(axis=2) < 200) for im in (sparse, dense)]
    assert ink[1] > ink[0] * 1.5


@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_comparison_is_a_png_of_the_asked_size(arm, paths, tmp_path, mode):
    path = figures.plot_comparison(arm, paths, tmp_path / "compare.png", clearance_mode=mode)
    assert png_size(path) == figures.COMPARISON_SIZE
    image = decoded(path)
    from matplotlib import colormaps

    for j in range(len(paths)):  # every method's line, in its own colour, in the angle and clearance panels
        assert pixels_of(image, colormaps["tab10"](j), tol=30) > 500
    assert sorted(p.name for p in tmp_path.iterdir()) == ["compare.png"]


def test_bad_path_leaves_nothing_behind(arm, paths, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(MjRedundError, match=r"^cannot write .*file/seq\.png: "):
        figures.plot_arm_sequence(arm, paths["near"], blocker / "seq.png", title="x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_failure_while_saving_keeps_the_old_figure(arm, paths, tmp_path, monkeypatch):
    target = tmp_path / "seq.png"
    target.write_bytes(b"previous figure")

    def broken(self, fname, **kwargs):
        with open(fname, "wb") as fh:
            fh.write(PNG_SIGNATURE)  # half a file, then the failure
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(figures.Figure, "savefig", broken)
    with pytest.raises(RuntimeError, match="disk on fire"):
        figures.plot_arm_sequence(arm, paths["near"], target, title="x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq.png"]
    assert target.read_bytes() == b"previous figure"


def test_bad_input_is_refused_with_exact_messages(arm, paths, tmp_path):
    q = paths["near"]
    with pytest.raises(MjRedundError, match=r"^figure path must end in \.png, not 'seq\.jpg'$"):
        figures.plot_arm_sequence(arm, q, tmp_path / "seq.jpg", title="x")
    with pytest.raises(MjRedundError, match=r"^every must be a whole number ≥ 1, not 0$"):
        figures.plot_arm_sequence(arm, q, tmp_path / "seq.png", title="x", every=0)
    with pytest.raises(MjRedundError, match=r"^q_refs must have shape \(K \+ 1, 4\), not \(5, 3\)$"):
        figures.plot_arm_sequence(arm, q[:5, :3], tmp_path / "seq.png", title="x")
    with pytest.raises(ParameterError, match=r"^clearance mode must be one of ccp, links, not 'all'$"):
        figures.plot_comparison(arm, paths, tmp_path / "c.png", clearance_mode="all")
    bad = q.copy()
    bad[3, 1] = np.nan
    with pytest.raises(MjRedundError, match=r"^q_refs of near holds non-finite joint angles$"):
        figures.plot_comparison(arm, {"near": bad}, tmp_path / "c.png", clearance_mode="ccp")
    with pytest.raises(MjRedundError, match=r"^plot_comparison needs at least one method$"):
        figures.plot_comparison(arm, {}, tmp_path / "c.png", clearance_mode="ccp")
    assert list(tmp_path.iterdir()) == []
