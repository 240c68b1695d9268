"""evaluation.report on a fake results/ tree: tables, commands, commits, the missing list, the
Markdown -> HTML converter, and a headless Chromium that loads every image of the page."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from evaluation.report import ReportConfig, main, markdown_to_html, run
from uvmaps.image_io import write_png

TABLE_A = """# Alpha scores

| method | PSNR | note |
|---|---:|:---:|
| ours | 21.50 | `mcg` a\\|b |
| mean | 17.16 | **base** |
"""

TABLE_B = "### Beta\n\n| k | v |\n|---|---|\n| x | 1 |\n"


def _fake_results(root: Path) -> Path:
    results = root / "results"
    alpha = results / "alpha"
    beta = results / "beta" / "run_one"
    recorded = {"command": ["python", "-m", "x.alpha", "--n", "3"], "commit": "abc1234"}
    for folder, table, config in ((alpha, TABLE_A, recorded), (beta, TABLE_B, {"seed": 7})):
        folder.mkdir(parents=True)
        (folder / "table.md").write_text(table)
        (folder / "config.json").write_text(json.dumps(config))
    rng = np.random.default_rng(0)
    write_png(alpha / "grid.png", rng.random((40, 60, 3)))
    write_png(beta / "sub" / "hist.png", rng.random((2000, 30, 4)))  # downscaled on copy
    (results / "cache" / "x").mkdir(parents=True)
    write_png(results / "cache" / "x" / "ignored.png", np.zeros((4, 4, 3)))
    return results


def test_markdown_to_html_tables() -> None:
    page = markdown_to_html(TABLE_A, heading_offset=1)
    assert "<h2>Alpha scores</h2>" in page
    assert page.count("<tr>") == 3
    assert '<th style="text-align:right">PSNR</th>' in page
    assert '<td style="text-align:center"><code>mcg</code> a|b</td>' in page
    assert "<strong>base</strong>" in page
    assert markdown_to_html("a < b\nand c") == "<p>a &lt; b and c</p>"


def test_report_pages(tmp_path: Path) -> None:
    results = _fake_results(tmp_path)
    out = results / "report"
    assert run(ReportConfig(results=results, out=out, max_figure_px=500)) == out
    md = (out / "report.md").read_text()
    page = (out / "report.html").read_text()

    # the tables, in both pages
    assert "| ours | 21.50 |" in md and "##### Beta" in md
    assert "<td>ours</td>" in page and "<h5>Beta</h5>" in page
    # recorded command and commit, and the fallbacks when they are not recorded
    assert "`python -m x.alpha --n 3` (recorded in config.json)" in md
    assert "`abc1234` (recorded in config.json)" in md
    assert "Command: not recorded in config.json (and no module evaluation.beta)" in md
    assert (
        "Commit: not recorded in config.json" in md
        and "Commit: not recorded in config.json" in page
    )
    # the missing list names every expected result
    for name in ("multipie_table", "reflectance_psnr", "relit", "identity", "prior_checks"):
        assert f"{name}: no " in md and f"<li>{name}: no " in page
    # figures copied beside the pages, the cache left out, large ones downscaled
    assert (out / "figures/alpha/grid.png").is_file()
    assert "figures/beta/run_one/sub/hist.png" in page
    assert "ignored.png" not in page
    from PIL import Image

    with Image.open(out / "figures/beta/run_one/sub/hist.png") as im:
        assert max(im.size) == 500
    # a second run does not list the report itself, and drops figures no longer there
    (results / "alpha" / "grid.png").unlink()
    run(ReportConfig(results=results, out=out, max_figure_px=500))
    assert not (out / "figures/alpha/grid.png").exists()
    assert "figures/report" not in (out / "report.html").read_text()


def test_bad_out_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    results = _fake_results(tmp_path)
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    assert main(["--results", str(results), "--out", str(blocker / "report")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("evaluation.report: error: --out ") and err.count("\n") == 1
    assert main(["--results", str(results), "--out", str(results / "alpha")]) == 2
    assert "holds a command's table.md" in capsys.readouterr().err


_CHECK_SCRIPT = """<script>
window.addEventListener("load", () => {
  for (const img of document.images) img.dataset.loaded = img.naturalWidth > 0 ? "yes" : "no";
  document.body.dataset.checked = "done";
});
</script>"""


def test_images_load_in_headless_chromium(tmp_path: Path) -> None:
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:  # ~290 MB of system packages: not installed by scripts/setup.sh
        pytest.skip("no chromium on PATH (apt-get install chromium)")
    results = _fake_results(tmp_path)
    out = run(ReportConfig(results=results, out=tmp_path / "moved" / "report"))
    page = (out / "report.html").read_text()
    n_images = page.count("<img ")
    assert n_images == 2
    # The page as written, plus a script marking each image, plus one broken image (the
    # check must be able to fail), saved beside it so that the relative paths resolve.
    probe = page.replace("</body>", '<img src="figures/none.png" alt="broken">\n'
                         + _CHECK_SCRIPT + "\n</body>")  # fmt: skip
    (out / "probe.html").write_text(probe)
    done = subprocess.run(
        [browser, "--headless", "--disable-gpu", "--no-sandbox", "--no-first-run",
         f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=5000",
         "--dump-dom", (out / "probe.html").as_uri()],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    dom = done.stdout
    assert 'data-checked="done"' in dom, done.stderr[-2000:]
    states = re.findall(r'<img [^>]*src="([^"]+)"[^>]*data-loaded="(yes|no)"', dom)
    assert len(states) == n_images + 1, dom[-2000:]
    assert [src for src, state in states if state == "no"] == ["figures/none.png"]
