"""The report's thumbnails of the spatial tasks: one PNG per task beside the page, the arm at home with its
contour, not blank, referenced by the page and report.md and loaded by chromium; a planar report has none;
without off-screen GL the report is still written and says so in one line."""

from __future__ import annotations

import io
import re
import sqlite3

import numpy as np
import pytest
from PIL import Image
from test_render import gl  # noqa: F401  (the fixture: skip without GL)
from test_report import _browser_or_skip, _chromium
from test_sweep_spatial import MODELS, PANDA_SHORT, PLANAR_SHORT

from mjredund import arms, render, report, report_cli, sweep_cli
from mjredund.errors import MjRedundError

PNG = b"\x89PNG\r\n\x1a\n"


def _sweep(tmp_path_factory, name: str, models: dict[str, str]):
    folder = tmp_path_factory.mktemp(name)
    for stem, text in models.items():
        (folder / f"{stem}.xml").write_text(text)
    db = folder / "runs.sqlite"
    # One cheap method, no simulation: the thumbnails need tasks with runs, not good runs.
    assert sweep_cli.main(["--tasks", str(folder), "--methods", "ejm", "--modes", "ccp,links", "--db", str(db),
                           "--workers", "0", "--quiet"]) == 0
    return db


@pytest.fixture(scope="module")
def spatial_db(tmp_path_factory):
    return _sweep(tmp_path_factory, "spatial", {"panda-short": PANDA_SHORT, "plane": PLANAR_SHORT})


@pytest.fixture(scope="module")
def spatial_report(spatial_db, tmp_path_factory, gl):  # noqa: F811
    out = tmp_path_factory.mktemp("report") / "report"
    assert report_cli.main([str(spatial_db), "--out", str(out), "--quiet"]) == 0
    return out


def test_each_spatial_task_gets_a_thumbnail_that_is_not_blank(spatial_report):
    files = sorted(p.name for p in (spatial_report / "thumbs").iterdir())
    assert files == ["panda_short.png"]  # the planar task has none
    data = (spatial_report / "thumbs" / "panda_short.png").read_bytes()
    assert data[:8] == PNG and len(data) < 30_000
    image = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
    assert image.shape == (render.THUMBNAIL_SIZE[1], render.THUMBNAIL_SIZE[0], 3)
    assert image.std() > 20 and len(np.unique(image.reshape(-1, 3), axis=0)) > 50


def test_the_page_and_report_md_reference_the_thumbnails(spatial_report, spatial_db):
    page = (spatial_report / "index.html").read_text()
    md = (spatial_report / "report.md").read_text()
    assert 'src="thumbs/panda_short.png"' in page and "(thumbs/panda_short.png)" in md
    assert "<figcaption>panda-short (panda)</figcaption>" in page
    assert "No thumbnails" not in page
    table = re.search(r'<table id="spatialtasks">.*?</table>', page).group(0)
    assert "plane" not in table
    feasible = sqlite3.connect(spatial_db).execute(
        "SELECT feasible_ccp, feasible_links FROM tasks WHERE arm = 'panda'").fetchone()
    ok = sqlite3.connect(spatial_db).execute(
        "SELECT mode, SUM(status = 'ok') > 0 FROM runs r JOIN tasks t USING (task_id) WHERE t.arm = 'panda' "
        "GROUP BY mode ORDER BY mode").fetchall()
    word = {1: "yes", 0: "no", None: "unknown"}
    cells = re.findall(r"<td[^>]*>([^<]*)</td>", table)
    assert cells == ["panda-short", "panda", word[feasible[0]], f"{ok[0][1]}/1", word[feasible[1]], f"{ok[1][1]}/1",
                     "thumbs/panda_short.png"]


def test_chromium_loads_the_thumbnails(spatial_report):
    sync_playwright = _browser_or_skip()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=_chromium(), args=["--headless", "--no-sandbox", "--disable-gpu"])
        try:
            page = browser.new_page()
            page.goto((spatial_report / "index.html").resolve().as_uri(), wait_until="load")
            thumbs = page.evaluate("() => [...document.querySelectorAll('div.gallery img')].map(i => "
                                   "[i.getAttribute('src'), i.complete, i.naturalWidth, i.naturalHeight])")
        finally:
            browser.close()
    assert thumbs == [["thumbs/panda_short.png", True, *render.THUMBNAIL_SIZE]]


def test_a_planar_report_has_no_thumbnails(tmp_path_factory, tmp_path):
    db = _sweep(tmp_path_factory, "planar", {"plane": PLANAR_SHORT})
    out = tmp_path / "report"
    assert report_cli.main([str(db), "--out", str(out), "--quiet"]) == 0
    page = (out / "index.html").read_text()
    assert not (out / "thumbs").exists() and "thumbs/" not in page and "Spatial tasks" not in page


def test_without_gl_the_report_is_written_and_says_so_once(spatial_db, tmp_path, monkeypatch):
    def no_gl():
        raise MjRedundError(render.gl_error_message("eglInitialize failed"))

    monkeypatch.setattr(render, "check_gl", no_gl)
    out = tmp_path / "report"
    assert report_cli.main([str(spatial_db), "--out", str(out), "--quiet"]) == 0
    page = (out / "index.html").read_text()
    assert not (out / "thumbs").exists() and "<img src=\"thumbs/" not in page
    lines = [line for line in page.splitlines() if "No thumbnails: off-screen rendering failed" in line]
    assert len(lines) == 1 and "eglInitialize failed" in lines[0]
    assert "No thumbnails: off-screen rendering failed" in (out / "report.md").read_text()


def test_a_thumbnail_is_the_same_twice_and_only_of_a_spatial_arm(gl):  # noqa: F811
    arm = arms.load_any(MODELS / "panda.xml")
    image = render.thumbnail(arm)
    assert np.array_equal(image, render.thumbnail(arm))
    # The contour (60 steps here: the four of the short task hide behind the tool) is drawn in green.
    rgb = image.astype(int)
    assert np.sum((rgb[..., 1] - rgb[..., 0] > 40) & (rgb[..., 1] - rgb[..., 2] > 20)) > 20
    with pytest.raises(MjRedundError, match="spatial arm"):
        render.thumbnail(arms.load_any(MODELS / "planar4r.xml"))


def test_tasks_that_share_a_name_get_files_of_their_own():
    tasks = [{"task_id": f"{i:x}" * 64, "name": name} for i, name in enumerate(["a-b", "a_b", "c"])]
    data = report.ReportData("x", {}, [], [], [], [], {}, [], {}, [], {}, [], {}, [], spatial_tasks=tasks)
    assert report.thumbnail_files(data) == {"0" * 64: "thumbs/a_b-000000000000.png",
                                            "1" * 64: "thumbs/a_b-111111111111.png", "2" * 64: "thumbs/c.png"}
