"""evaluation.report on a fake results/ tree shaped like the default runs' outputs: the sections,
the runs' commands, commits and times, the links, the length bound, the warning for folders no
default command writes, atomic writes, the Markdown -> HTML converter, and headless Chromium
loading every image of the page."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np
import pytest

from evaluation.report import DEFAULT_OUTPUTS, ReportConfig, main, markdown_to_html, run
from uvmaps.image_io import write_png

TABLE = """# Alpha scores

| method | PSNR | note |
|---|---:|:---:|
| ours | 21.50 | `mcg` a\\|b |
| mean | 17.16 | **base** |
"""

# Tables with as many sections and rows as the default commands write (multipie_table: five
# tables of 16, 16, 9, 8 and 9 rows, ...), so that the length bound is tested at full size.
SECTIONS = {
    "multipie_table": (16, 16, 9, 8, 9),
    "multipie_table_fitted": (14, 14, 8, 8, 9),
    "reflectance_psnr": (7, 5, 6),
    "relit": (5, 5, 5),
    "identity": (4, 7),
    "prior_checks": (4, 4, 7),
}
PRIOR_CHECK_RUNS = ("on_compact", "on_default", "repaint_seam")
"""prior_checks holds one run per checkpoint or sampler (more than the one default run)."""

FIGURES = {
    "multipie_table": ("psnr_by_yaw.png", "examples.png"),
    "multipie_table_fitted": ("psnr_by_yaw.png", "examples.png"),
    "reflectance_psnr": ("psnr_by_yaw.png", "examples.png"),
    "relit": ("summary.png", "face_0005_00.png", "face_0014_03.png", "face_0020_02.png"),
    "identity": ("identity_hist.png", "previews/astronaut.png"),
    "prior_checks": ("prior_checks.png",),
}
SHOWN = {"multipie_table": 1, "multipie_table_fitted": 1, "reflectance_psnr": 1, "relit": 4,
         "identity": 1, "prior_checks": 1}  # fmt: skip
"""How many of each run's FIGURES the page shows (the others are linked)."""


def _table(folder: str, rows: tuple[int, ...]) -> str:
    parts = []
    for k, n in enumerate(rows):
        parts += [f"### {folder} table {k}", "", "| method | 0° | ±30° | ±60° | ±90° |",
                  "|---|---|---|---|---|"]  # fmt: skip
        parts += [f"| m{i} | 1.{i} | 2.{i} | 3.{i} | 4.{i} |" for i in range(n)]
        parts += ["", f"Note on {folder} table {k}.", ""]
    return "\n".join(parts)


def _fake_tree(root: Path) -> Path:
    results = root / "results"
    rng = np.random.default_rng(0)
    for output in DEFAULT_OUTPUTS:
        name = output.folder
        runs = [f"{name}/{r}" for r in PRIOR_CHECK_RUNS] if name == "prior_checks" else [name]
        for k, run_name in enumerate(runs):
            folder = results / run_name
            folder.mkdir(parents=True)
            (folder / "table.md").write_text(_table(run_name, SECTIONS[name]))
            config = {"seed": 0, "command": f"python -m evaluation.{name} --threads 2",
                      "commit": f"c0ffee{k}"}  # fmt: skip
            if name == "relit":
                config["seconds"] = 16.8
            (folder / "config.json").write_text(json.dumps(config))
            for fig in FIGURES[name]:
                write_png(folder / fig, rng.random((6, 8, 3)))
    (results / "prior_checks" / "README.md").write_text("# Prior checks\n")
    (results / "multipie_table" / "metrics.csv").write_text(
        "sample,method,seconds\na,mean,0.5\na,mcg,90\nb,mcg,89.5\n"
    )
    probe = results / "old_probe"  # not a default output
    probe.mkdir()
    (probe / "table.md").write_text("### Probe table\n\n| k | v |\n|---|---|\n| x | 1 |\n")
    write_png(probe / "probe.png", rng.random((4, 4, 3)))
    (results / "cache" / "x").mkdir(parents=True)
    write_png(results / "cache" / "x" / "ignored.png", np.zeros((4, 4, 3)))
    (root / "experiments").mkdir()
    (root / "experiments" / "README.md").write_text("# Experiments\n")
    return results


def _report(root: Path) -> tuple[Path, str, str]:
    results = _fake_tree(root)
    out = run(ReportConfig(results=results, out=results / "report",
                           experiments=root / "experiments"))  # fmt: skip
    return out, (out / "report.md").read_text(), (out / "report.html").read_text()


def test_markdown_to_html() -> None:
    page = markdown_to_html(TABLE + "\n- one [x](a/b.png)\n- `c`\n\n![cap](d%20e.png)\n")
    assert '<h1 id="alpha-scores">Alpha scores</h1>' in page
    assert page.count("<tr>") == 3
    assert '<th style="text-align:right">PSNR</th>' in page
    assert '<td style="text-align:center"><code>mcg</code> a|b</td>' in page
    assert "<strong>base</strong>" in page
    assert '<ul>\n<li>one <a href="a/b.png">x</a></li>\n<li><code>c</code></li>\n</ul>' in page
    assert '<img src="d%20e.png" alt="cap">' in page
    assert markdown_to_html("a < b\nand c") == "<p>a &lt; b and c</p>"
    assert markdown_to_html("## A b\n\n## A b") == '<h2 id="a-b">A b</h2>\n<h2 id="a-b-1">A b</h2>'


def test_dashboard_sections(tmp_path: Path) -> None:
    out, md, page = _report(tmp_path)
    assert md.count("\n") <= 800
    headings = re.findall(r"^## (.+)$", md, flags=re.MULTILINE)
    assert headings == ["Runs", "Contents", *(o.title for o in DEFAULT_OUTPUTS), "Experiments"]
    # every default run's table, in both pages, and its command and commit
    for output in DEFAULT_OUTPUTS:
        name = output.folder
        runs = [f"{name}/{r}" for r in PRIOR_CHECK_RUNS] if name == "prior_checks" else [name]
        for run_name in runs:
            assert f"{run_name} table 0" in md and f"{run_name} table 0</h" in page
            assert "| m3 | 1.3 | 2.3 | 3.3 | 4.3 |" in md
            assert f"](../{run_name})" in md
    assert md.count("`python -m evaluation.relit --threads 2`") == 2  # the Runs table, the section
    assert "`c0ffee2`" in md
    # several runs of one output are sub-sections, their tables one level below
    assert "### prior_checks/on_default" in md and "#### prior_checks/on_default table 1" in md
    assert "### multipie_table table 1" in md
    # times: recorded, summed from metrics.csv, or said to be missing
    assert "| 17 s |" in md
    assert "| 3 min of completion (sum of metrics.csv) |" in md
    assert "| not recorded |" in md
    # the shown figures and the linked ones
    for name, figures in FIGURES.items():
        for k, fig in enumerate(figures):
            folder = f"{name}/on_compact" if name == "prior_checks" else name
            shown = f"![{fig}](../{folder}/{fig})" in md
            assert shown == (k < SHOWN[name]), (name, fig)
            assert f"(../{folder}/{fig})" in md
    # a folder no default command writes is named once, as a warning, and not sectioned
    assert "**Warning, not default outputs**" in md and "[old_probe/](../old_probe)" in md
    assert "Probe table" not in md and "probe.png" not in md and "Probe table" not in page
    assert "cache" not in md and "ignored.png" not in page
    # the experiments index last
    assert md.rstrip().endswith("(../../experiments/README.md).")
    # nothing else beside the pages: the figures are linked, not copied
    assert sorted(p.name for p in out.iterdir()) == ["report.html", "report.md"]


def test_links_resolve(tmp_path: Path) -> None:
    out, md, page = _report(tmp_path)
    md_links = re.findall(r"\]\(([^)\s]+)\)", md)
    html_links = re.findall(r'(?:href|src)="([^"]+)"', page)
    assert len(md_links) > 40 and len(html_links) >= len(md_links)
    ids = set(re.findall(r' id="([^"]+)"', page))
    for link in md_links + html_links:
        if link.startswith("#"):
            assert link[1:] in ids, link
        else:
            assert (out / unquote(link)).exists(), link


def test_missing_default_output(tmp_path: Path) -> None:
    results = _fake_tree(tmp_path)
    shutil.rmtree(results / "identity")
    (results / "relit" / "table.md").unlink()
    nowhere = tmp_path / "no_experiments"
    out = run(ReportConfig(results=results, out=results / "report", experiments=nowhere))
    md = (out / "report.md").read_text()
    assert "| identity | **missing** | | |" in md
    assert "**Missing:** no table.md or config.json in `" in md and "/identity/`." in md
    assert "Identity of the reconstructions" not in md
    assert "**Missing:** `relit/table.md`." in md
    assert "(not found: " in md and "no_experiments/README.md)" in md


def test_writes_are_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out, md, page = _report(tmp_path)
    write_text = Path.write_text

    def half_then_fail(self: Path, text: str, *args: object, **kwargs: object) -> int:
        write_text(self, text[: len(text) // 2])
        raise OSError("disk full")

    monkeypatch.setattr(Path, "write_text", half_then_fail)
    with pytest.raises(OSError, match="disk full"):
        run(ReportConfig(results=out.parent, out=out))
    monkeypatch.undo()
    assert (out / "report.md").read_text() == md and (out / "report.html").read_text() == page
    assert sorted(p.name for p in out.iterdir()) == ["report.html", "report.md"]


def test_bad_out_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    results = _fake_tree(tmp_path)
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    assert main(["--results", str(results), "--out", str(blocker / "report")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("evaluation.report: error: --out ") and err.count("\n") == 1
    assert main(["--results", str(results), "--out", str(results / "relit")]) == 2
    assert "holds a command's table.md" in capsys.readouterr().err


APT_LINE = "apt-get install -y chromium"
_CHECK_SCRIPT = """<script>
window.addEventListener("load", () => {
  for (const img of document.images) {
    img.dataset.loaded = img.complete && img.naturalWidth > 0 ? "yes" : "no";
    img.dataset.url = img.currentSrc;
  }
  document.body.dataset.tables = document.querySelectorAll("table").length;
  document.body.dataset.checked = "done";
});
</script>"""


def _browser() -> str | None:
    for name in ("chromium", "chromium-browser", "/usr/bin/chromium"):
        found = shutil.which(name)
        if found:
            return found
    return None


def test_images_load_in_headless_chromium(tmp_path: Path) -> None:
    browser = _browser()
    if browser is None:
        if os.environ.get("RELIGHTIFY_ALLOW_NO_BROWSER") == "1":
            pytest.skip("no chromium (RELIGHTIFY_ALLOW_NO_BROWSER=1)")
        pytest.fail(f"no chromium on PATH: run `sudo {APT_LINE}` (scripts/setup.sh does as "
                    "root), or set RELIGHTIFY_ALLOW_NO_BROWSER=1 to skip this test")  # fmt: skip
    out, _, page = _report(tmp_path)
    n_images, n_tables = page.count("<img "), page.count("<table>")
    assert n_images == sum(SHOWN.values()) + len(PRIOR_CHECK_RUNS) - 1
    # The page as written, plus a script marking each image, plus one broken image (the
    # check must be able to fail), saved beside it so that the relative paths resolve.
    probe = page.replace("</body>", '<img src="../none.png" alt="broken">\n'
                         + _CHECK_SCRIPT + "\n</body>")  # fmt: skip
    (out / "probe.html").write_text(probe)
    done = subprocess.run(
        [browser, "--headless", "--disable-gpu", "--no-sandbox", "--no-first-run",
         "--disable-dev-shm-usage", f"--user-data-dir={tmp_path / 'profile'}",
         "--virtual-time-budget=5000", "--dump-dom", (out / "probe.html").as_uri()],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    dom = done.stdout
    assert 'data-checked="done"' in dom, done.stderr[-2000:]
    runs = {o.folder: len(PRIOR_CHECK_RUNS) if o.folder == "prior_checks" else 1
            for o in DEFAULT_OUTPUTS}  # fmt: skip
    assert n_tables == 1 + sum(len(SECTIONS[name]) * n for name, n in runs.items())  # + Runs
    assert f'data-tables="{n_tables}"' in dom
    states = re.findall(r'<img [^>]*src="([^"]+)"[^>]*data-loaded="(yes|no)" data-url="([^"]+)"',
                        dom)  # fmt: skip
    assert len(states) == n_images + 1, dom[-2000:]
    assert [src for src, state, _ in states if state == "no"] == ["../none.png"]
    results = out.parent.resolve()
    for src, _, url in states[:-1]:
        path = Path(unquote(urlparse(url).path))
        assert path.is_file() and path.resolve().is_relative_to(results), (src, url)
