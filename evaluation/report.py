"""``python -m evaluation.report``: the dashboard of the default evaluation runs (HTML, Markdown).

Reads ``--results`` (default ``results/``) only; nothing is recomputed. For each folder of
:data:`DEFAULT_OUTPUTS` (what the default evaluation commands write for the shipped checkpoint)
the page shows its ``table.md``, its headline figures and, from its ``config.json``, the
command, the commit and the time of the run. A default output whose folder or ``table.md`` is
missing is listed as missing; any other folder of ``--results`` is listed as not a default
output (experiments belong in ``experiments/``, whose index the page links at the end).

Writes ``report.md`` and ``report.html`` into ``--out`` (default ``results/report``), each
atomically. Figures are not copied: both pages link the PNGs in their result folders by
relative paths, so open the pages where they were written (``results/report/`` beside the
result folders). The HTML is made from the Markdown by :func:`markdown_to_html`.
"""

from __future__ import annotations

import csv
import html
import json
import os
import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

from uvmaps.image_io import atomic_path, output_folder_problem

__all__ = [
    "DEFAULT_OUTPUTS",
    "DefaultOutput",
    "ReportConfig",
    "ReportError",
    "Run",
    "find_runs",
    "main",
    "markdown_to_html",
    "other_folders",
    "render_markdown",
    "run",
]


@dataclass(frozen=True)
class DefaultOutput:
    """A folder of ``results/`` that a default evaluation command writes."""

    folder: str
    title: str
    figures: tuple[str, ...]
    """Glob patterns of the headline figures in a run's folder, shown in this order."""


DEFAULT_OUTPUTS = (
    DefaultOutput("multipie_table", "Texture completion by yaw (Table 1)", ("psnr_by_yaw.png",)),
    DefaultOutput(
        "multipie_table_fitted", "Completion through the fitted geometry", ("psnr_by_yaw.png",)
    ),
    DefaultOutput(
        "reflectance_psnr", "Reflectance from one view (Tables 2-4)", ("psnr_by_yaw.png",)
    ),
    DefaultOutput("relit", "Relit renders", ("summary.png", "*.png")),
    DefaultOutput("identity", "Identity of the reconstructions", ("identity_hist.png",)),
    DefaultOutput("prior_checks", "Prior checks: spread and seam", ("prior_checks.png",)),
)
"""The dashboard's sections, in page order."""

SKIPPED = ("cache", "report")
"""Top-level folders of ``results/`` that hold no run: the evaluation commands' cache and the
default ``--out`` of this page."""

REPORT_PAGE = "report.html"
REPORT_MARKDOWN = "report.md"


@dataclass
class ReportConfig:
    """Options of ``python -m evaluation.report``."""

    results: Path = Path("results")
    """Folder of the default evaluation runs (one sub-folder per command)."""
    out: Path = Path("results/report")
    """Output folder: report.html and report.md."""
    experiments: Path = Path("experiments")
    """Folder of the experiments, whose README.md (the index) the page links."""


class ReportError(ValueError):
    """A results folder or output folder that cannot be used; the message names it."""


@dataclass
class Run:
    """One run of a default command: a folder with a ``table.md`` and/or ``config.json``."""

    name: str
    """Path relative to the results folder, e.g. ``relit`` or ``prior_checks/seamless``."""
    path: Path
    config: dict[str, Any] | None = None
    figures: list[Path] = field(default_factory=list)
    """Headline figures, shown on the page."""
    other_figures: list[Path] = field(default_factory=list)
    """The folder's other PNGs, linked."""

    @property
    def table(self) -> Path | None:
        path = self.path / "table.md"
        return path if path.is_file() else None

    @property
    def command(self) -> str:
        recorded = (self.config or {}).get("command")
        if isinstance(recorded, list):
            return shlex.join(str(a) for a in recorded)
        return recorded if isinstance(recorded, str) else "not recorded"

    @property
    def commit(self) -> str:
        recorded = (self.config or {}).get("commit", (self.config or {}).get("code_version"))
        return recorded if isinstance(recorded, str) else "not recorded"

    @property
    def time(self) -> str:
        """The run's wall time from config.json, else the completions' time (the sum of
        metrics.csv's ``seconds``, when above 0), said so."""
        seconds = (self.config or {}).get("seconds")
        if isinstance(seconds, (int, float)):
            return _duration(seconds)
        summed = _metrics_seconds(self.path / "metrics.csv")
        if summed:
            return f"{_duration(summed)} of completion (sum of metrics.csv)"
        return "not recorded"


# ---------------------------------------------------------------------------- reading


def _is_run(folder: Path) -> bool:
    return (folder / "table.md").is_file() or (folder / "config.json").is_file()


def _read_config(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ReportError(f"{path}: not readable JSON ({err})") from err
    if not isinstance(record, dict):
        raise ReportError(f"{path}: expected a JSON object, found {type(record).__name__}")
    return record


def _metrics_seconds(path: Path) -> float | None:
    """Sum of the ``seconds`` column of a metrics.csv, or None without one."""
    if not path.is_file():
        return None
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    try:
        values = [float(r["seconds"]) for r in rows]
    except (KeyError, TypeError, ValueError):
        return None
    return sum(values) if values else None


def _duration(seconds: float) -> str:
    if seconds < 1:
        return "under 1 s"
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def _pngs(folder: Path) -> list[Path]:
    """PNGs in ``folder`` and its sub-folders that are not runs themselves."""
    found = sorted(p for p in folder.glob("*.png") if not p.name.startswith("."))
    for sub in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
        if not _is_run(sub):
            found += _pngs(sub)
    return found


def _read_run(results: Path, folder: Path, output: DefaultOutput) -> Run:
    figures: list[Path] = []
    for pattern in output.figures:
        figures += [p for p in sorted(folder.glob(pattern)) if p not in figures]
    others = [p for p in _pngs(folder) if p not in figures]
    return Run(name=folder.relative_to(results).as_posix(), path=folder,
               config=_read_config(folder / "config.json"), figures=figures,
               other_figures=others)  # fmt: skip


def find_runs(results: Path, output: DefaultOutput) -> list[Run]:
    """The runs of one default output: its folder, if it holds a table.md or config.json, and
    each sub-folder that does (e.g. one per checkpoint)."""
    folder = results / output.folder
    if not folder.is_dir():
        return []
    subs = sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith("."))
    candidates = [folder] + [p for p in subs if _is_run(p)]
    return [_read_run(results, p, output) for p in candidates if _is_run(p)]


def other_folders(results: Path, skip: tuple[Path, ...] = ()) -> list[str]:
    """Top-level folders of ``results`` that no default command writes (hidden folders,
    :data:`SKIPPED` and folders in ``skip`` left out)."""
    known = {o.folder for o in DEFAULT_OUTPUTS} | set(SKIPPED)
    skip_resolved = {p.resolve() for p in skip}
    return [p.name for p in sorted(results.iterdir())
            if p.is_dir() and p.name not in known and not p.name.startswith(".")
            and p.resolve() not in skip_resolved]  # fmt: skip


# ---------------------------------------------------------------------------- the page


def _link(path: Path, out: Path) -> str:
    """``path`` relative to the report folder (posix, percent-encoded), for a link."""
    return quote(Path(os.path.relpath(path.resolve(), out.resolve())).as_posix())


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _shift_headings(text: str, top: int) -> str:
    """Markdown ``text`` with its ATX headings moved so that the highest becomes level ``top``
    (levels kept in 1..6)."""
    levels = [len(m.group(1)) for m in re.finditer(r"^(#{1,6})\s", text, flags=re.MULTILINE)]
    if not levels:
        return text
    offset = top - min(levels)
    return re.sub(r"^(#{1,6})(?=\s)",
                  lambda m: "#" * max(1, min(6, len(m.group(1)) + offset)), text,
                  flags=re.MULTILINE)  # fmt: skip


def _run_lines(r: Run, out: Path, level: int) -> list[str]:
    """The Markdown of one run: how it was made, its table, its figures."""
    parts = []
    made = f"`{r.command}`" if r.command != "not recorded" else "command not recorded"
    commit = f"`{r.commit}`" if r.commit != "not recorded" else "commit not recorded"
    source = f" ([config.json]({_link(r.path / 'config.json', out)}))" if r.config else ""
    parts += [f"Made by {made} at {commit}; time: {r.time}{source}.", ""]
    if r.table is not None:
        parts += [_shift_headings(r.table.read_text().strip(), level), ""]
    else:
        parts += [f"**Missing:** `{r.name}/table.md`.", ""]
    for fig in r.figures:
        parts += [f"![{fig.relative_to(r.path).as_posix()}]({_link(fig, out)})", ""]
    if r.other_figures:
        links = [f"[{p.relative_to(r.path).as_posix()}]({_link(p, out)})" for p in r.other_figures]
        parts += ["More figures: " + ", ".join(links) + ".", ""]
    return parts


def render_markdown(results: Path, out: Path, experiments: Path, commit: str) -> str:
    """The dashboard as Markdown, with links relative to ``out``."""
    runs = {o.folder: find_runs(results, o) for o in DEFAULT_OUTPUTS}
    missing = [o.folder for o in DEFAULT_OUTPUTS if not runs[o.folder]]
    extra = other_folders(results, skip=(out,))
    index = experiments / "README.md"
    parts = ["# Relightify results", "",
             f"The default evaluation commands' outputs in `{results.as_posix()}/`, made into "
             f"this page by `python -m evaluation.report` at commit `{commit}` (nothing "
             "recomputed). The figures are linked from their result folders: open the page "
             "where it was written.", ""]  # fmt: skip

    parts += ["## Runs", "", "| output | command | commit | time |", "|---|---|---|---|"]
    for o in DEFAULT_OUTPUTS:
        for r in runs[o.folder]:
            parts.append(f"| [{r.name}]({_link(r.path, out)}) | `{_cell(r.command)}` "
                         f"| `{_cell(r.commit)}` | {_cell(r.time)} |")  # fmt: skip
        if not runs[o.folder]:
            parts.append(f"| {o.folder} | **missing** | | |")
    parts.append("")
    if missing:
        named = ", ".join(f"`{results.as_posix()}/{m}/`" for m in missing)
        parts += [f"**Missing:** no table.md or config.json in {named}.", ""]
    if extra:
        parts += ["**Warning, not default outputs** (experiments belong in "
                  f"[experiments/]({_link(index, out)})): "
                  + ", ".join(f"[{name}/]({_link(results / name, out)})" for name in extra)
                  + ".", ""]  # fmt: skip

    parts += ["## Contents", ""]
    parts += [f"- [{o.title}](#{_anchor(o.title)})" for o in DEFAULT_OUTPUTS if runs[o.folder]]
    parts += ["- [Experiments](#experiments)", ""]
    for o in DEFAULT_OUTPUTS:
        if not runs[o.folder]:
            continue
        folder = results / o.folder
        parts += [f"## {o.title}", "", f"Folder: [{o.folder}/]({_link(folder, out)})"
                  + (f"; notes: [README.md]({_link(folder / 'README.md', out)})"
                     if (folder / "README.md").is_file() else "") + ".", ""]  # fmt: skip
        several = len(runs[o.folder]) > 1
        for r in runs[o.folder]:
            if several:
                parts += [f"### {r.name}", ""]
            parts += _run_lines(r, out, level=4 if several else 3)

    found = "" if index.is_file() else f" (not found: {index.as_posix()})"
    parts += ["## Experiments", "",
              "Ablations and probes beyond the default commands, one folder each: "
              f"[{index.as_posix()}]({_link(index, out)}){found}."]  # fmt: skip
    return "\n".join(parts).rstrip() + "\n"


# ---------------------------------------------------------------------------- Markdown -> HTML

_SEPARATOR_CELL = re.compile(r"^\s*:?-{3,}:?\s*$")
_IMAGE_LINE = re.compile(r"^!\[([^\]]*)\]\(([^)\s]+)\)$")


def _cells(line: str) -> list[str]:
    """The cells of one pipe-table row; ``\\|`` is a literal bar."""
    body = line.strip()
    body = body[1:] if body.startswith("|") else body
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", body)]


def _inline(text: str) -> str:
    """Escape ``text`` and render `code`, **bold** and [links](href)."""
    out = []
    for part in re.split(r"(`[^`]*`)", text):
        if len(part) >= 2 and part.startswith("`") and part.endswith("`"):
            out.append(f"<code>{html.escape(part[1:-1])}</code>")
            continue
        part = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", html.escape(part))
        out.append(re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", r'<a href="\2">\1</a>', part))
    return "".join(out)


def _table_html(lines: list[str], start: int) -> tuple[str, int]:
    """The pipe table whose header row is ``lines[start]``, as HTML, and the index of the first
    line after it."""
    header, separator = _cells(lines[start]), _cells(lines[start + 1])
    aligns = []
    for cell in separator:
        cell = cell.strip()
        left, right = cell.startswith(":"), cell.endswith(":")
        aligns.append("center" if left and right else "right" if right else "left" if left else "")

    def row(cells: list[str], tag: str) -> str:
        cells = (cells + [""] * len(header))[: len(header)]
        tds = []
        for cell, align in zip(cells, aligns, strict=False):
            style = f' style="text-align:{align}"' if align else ""
            tds.append(f"<{tag}{style}>{_inline(cell)}</{tag}>")
        return "<tr>" + "".join(tds) + "</tr>"

    end = start + 2
    while end < len(lines) and lines[end].lstrip().startswith("|"):
        end += 1
    body = "\n".join(row(_cells(line), "td") for line in lines[start + 2 : end])
    return (f"<table>\n<thead>{row(header, 'th')}</thead>\n<tbody>\n{body}\n</tbody>\n</table>",
            end)  # fmt: skip


def _anchor(title: str) -> str:
    """GitHub's heading anchor: lower case, punctuation dropped, spaces as hyphens."""
    return re.sub(r"[^\w\- ]", "", title.lower()).replace(" ", "-")


def _heading_html(level: int, title: str, ids: dict[str, int]) -> str:
    """An ``<hN>`` with GitHub's anchor as its id (``-1``, ``-2``, ... on repeats, counted in
    ``ids``)."""
    anchor = _anchor(title)
    seen = ids.get(anchor, 0)
    ids[anchor] = seen + 1
    anchor = f"{anchor}-{seen}" if seen else anchor
    return f'<h{level} id="{html.escape(anchor)}">{_inline(title)}</h{level}>'


def markdown_to_html(text: str) -> str:
    """HTML of the Markdown subset the ``table.md`` files and the report use: ATX headings
    (with GitHub's anchors as ids), pipe tables (a header row, a ``|---|`` separator row,
    optional ``:`` alignment), ``- `` lists, lines that are one ``![alt](src)`` image,
    paragraphs, and inline `code`, **bold** and [links](href). Other syntax is kept as
    escaped paragraph text."""
    lines = text.splitlines()
    blocks: list[str] = []
    paragraph: list[str] = []
    items: list[str] = []
    ids: dict[str, int] = {}

    def flush() -> None:
        if paragraph:
            blocks.append("<p>" + _inline(" ".join(s.strip() for s in paragraph)) + "</p>")
            paragraph.clear()
        if items:
            blocks.append("<ul>\n" + "\n".join(f"<li>{_inline(i)}</li>" for i in items)
                          + "\n</ul>")  # fmt: skip
            items.clear()

    i = 0
    while i < len(lines):
        line = lines[i]
        heading = re.match(r"^(#{1,6})\s+(.*?)\s*#*\s*$", line)
        image = _IMAGE_LINE.match(line.strip())
        is_table = (line.lstrip().startswith("|") and i + 1 < len(lines)
                    and all(_SEPARATOR_CELL.match(c) for c in _cells(lines[i + 1])))  # fmt: skip
        if not line.strip() or heading or image or is_table:
            flush()
        if heading:
            blocks.append(_heading_html(len(heading.group(1)), heading.group(2), ids))
        elif image:
            alt, src = html.escape(image.group(1)), html.escape(image.group(2))
            blocks.append(f'<figure><a href="{src}"><img src="{src}" alt="{alt}"></a>'
                          f"<figcaption>{alt}</figcaption></figure>")  # fmt: skip
        elif is_table:
            table, i = _table_html(lines, i)
            blocks.append(table)
            continue
        elif line.startswith("- "):
            if paragraph:
                flush()
            items.append(line[2:].strip())
        elif line.strip():
            if items:
                flush()
            paragraph.append(line)
        i += 1
    flush()
    return "\n".join(blocks)


_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em; }
table { border-collapse: collapse; margin: 1em 0; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; }
thead th { background: #f2f2f2; }
td { font-variant-numeric: tabular-nums; }
figure { margin: 1em 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
code { background: #f6f6f6; }
"""


def _html_page(markdown: str) -> str:
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>Relightify results</title>\n<style>{_STYLE}</style>\n</head>\n<body>\n"
            f"{markdown_to_html(markdown)}\n</body>\n</html>\n")  # fmt: skip


# ---------------------------------------------------------------------------- command


def run(cfg: ReportConfig) -> Path:
    """Write ``report.md`` and ``report.html`` into ``cfg.out``; return it."""
    from uvmaps.cli import invocation

    problem = output_folder_problem(cfg.out)
    if problem:
        raise ReportError(problem)
    if not cfg.results.is_dir():
        raise ReportError(f"--results {cfg.results}: not a folder")
    if _is_run(cfg.out):
        raise ReportError(f"--out {cfg.out}: holds a command's table.md or config.json; "
                          "choose a folder of its own")  # fmt: skip
    markdown = render_markdown(cfg.results, cfg.out, cfg.experiments, invocation()["commit"])
    page = _html_page(markdown)  # both made before either is written
    for name, text in ((REPORT_MARKDOWN, markdown), (REPORT_PAGE, page)):
        with atomic_path(cfg.out / name) as tmp:
            tmp.write_text(text)
    return cfg.out


def main(argv: list[str] | None = None) -> int:
    from uvmaps.cli import cli_main

    def report(_cfg: ReportConfig, out: Path) -> str:
        lines = (out / REPORT_MARKDOWN).read_text().count("\n")
        return f"wrote {out / REPORT_PAGE} and {out / REPORT_MARKDOWN} ({lines} lines)"

    return cli_main("evaluation.report", ReportConfig, run, report, (ReportError, OSError), argv,
                    __doc__.splitlines()[0])  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
