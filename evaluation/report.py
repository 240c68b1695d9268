"""``python -m evaluation.report``: one page (HTML and the same as Markdown) of every saved result.

Reads ``--results`` (default ``results/``) only: every folder there that holds a ``table.md``
or a ``config.json`` (or, at the top level, PNG figures) is one section, with its tables, its
figures, the command that made it and the commit. Nothing is recomputed. The expected results
of the evaluation suite (:data:`EXPECTED`) that have no folder with a ``table.md`` are listed
as missing at the top of the page.

Command: ``config.json["command"]`` when the command recorded it; otherwise rebuilt as
``python -m evaluation.<folder>`` with the settings of ``config.json`` that differ from the
current defaults of that module's config dataclass (and said so). Commit:
``config.json["commit"]`` when recorded; otherwise the last commit that changed the folder
(``git log -1 -- <folder>``), said so, with a warning when the folder has uncommitted changes.

Writes into ``--out`` (default ``results/report``): ``report.html``, ``report.md`` and
``figures/<folder>/<name>.png``: copies of the figures, downscaled (Lanczos) to at most
``--max-figure-px`` on the long side and stored as RGB when their alpha is opaque, so that
the folder works on its own. The links to each result folder's ``README.md`` are relative, so
they work while ``--out`` moves together with ``results/``. Every file is written atomically;
figures of an earlier report that are no longer referenced are removed.
"""

from __future__ import annotations

import dataclasses
import html
import importlib
import importlib.util
import json
import os
import re
import shlex
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uvmaps.cli import jsonable
from uvmaps.image_io import atomic_path, output_folder_problem

__all__ = [
    "EXPECTED",
    "ReportConfig",
    "ReportError",
    "ResultFolder",
    "find_result_folders",
    "main",
    "markdown_to_html",
    "run",
]

EXPECTED = ("multipie_table", "reflectance_psnr", "relit", "identity", "prior_checks")
"""Folders of ``results/`` the evaluation suite makes (issues 12-14); each should hold a table."""

SKIPPED = ("cache",)
"""Top-level folders of ``results/`` that hold no results (the evaluation commands' cache)."""

REPORT_PAGE = "report.html"


@dataclass
class ReportConfig:
    """Options of ``python -m evaluation.report``."""

    results: Path = Path("results")
    """Folder of saved results (one sub-folder per command)."""
    out: Path = Path("results/report")
    """Output folder: report.html, report.md, figures/."""
    max_figure_px: int = 1000
    """Longest side of the copied figures (larger ones are downscaled)."""


class ReportError(ValueError):
    """A results folder or output folder that cannot be used; the message names it."""


@dataclass
class ResultFolder:
    """One section of the report: a folder of ``results/`` and what it holds."""

    name: str
    """Path relative to the results folder, e.g. ``prior_checks/compact_default_on_default``."""
    path: Path
    tables: list[Path] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    config: dict[str, Any] | None = None
    notes: Path | None = None
    """The folder's README.md, if it has one."""
    command: str | None = None
    command_source: str = "not recorded"
    commit: str | None = None
    commit_source: str = "not recorded"


# ---------------------------------------------------------------------------- reading


def _is_result_folder(folder: Path) -> bool:
    return (folder / "table.md").is_file() or (folder / "config.json").is_file()


def _figures_of(folder: Path) -> list[Path]:
    """PNGs in ``folder`` and its sub-folders that are not result folders themselves."""
    found = sorted(p for p in folder.glob("*.png") if not p.name.startswith("."))
    for sub in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
        if not _is_result_folder(sub):
            found += _figures_of(sub)
    return found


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


def find_result_folders(results: Path, skip: tuple[Path, ...] = ()) -> list[ResultFolder]:
    """Every result folder under ``results`` (sorted by name): a top-level folder with a
    table.md, a config.json or PNGs, and any deeper folder with a table.md or config.json.
    :data:`SKIPPED`, hidden folders, folders in ``skip`` and earlier reports are left out."""
    skip_resolved = {p.resolve() for p in skip}
    found: list[ResultFolder] = []

    def visit(folder: Path, top: bool) -> None:
        if folder.resolve() in skip_resolved or (folder / REPORT_PAGE).is_file():
            return
        has_own = _is_result_folder(folder)
        if has_own or (top and any(folder.glob("*.png"))):
            found.append(_read_folder(results, folder))
        for sub in sorted(p for p in folder.iterdir() if p.is_dir()):
            if not sub.name.startswith(".") and (not has_own or _is_result_folder(sub)):
                visit(sub, top=False)

    for top in sorted(p for p in results.iterdir() if p.is_dir()):
        if top.name not in SKIPPED and not top.name.startswith("."):
            visit(top, top=True)
    return sorted(found, key=lambda f: f.name)


def _read_folder(results: Path, folder: Path) -> ResultFolder:
    name = folder.relative_to(results).as_posix()
    tables = [folder / "table.md"] if (folder / "table.md").is_file() else []
    notes = folder / "README.md"
    r = ResultFolder(name=name, path=folder, tables=tables, figures=_figures_of(folder),
                     config=_read_config(folder / "config.json"),
                     notes=notes if notes.is_file() else None)  # fmt: skip
    r.command, r.command_source = _command(name.split("/")[0], r.config)
    r.commit, r.commit_source = _commit(folder, r.config)
    return r


def _command(module_name: str, config: dict[str, Any] | None) -> tuple[str | None, str]:
    """The command that made a folder and where that answer comes from."""
    if config is None:
        return None, "not recorded (no config.json)"
    recorded = config.get("command")
    if isinstance(recorded, list):
        return shlex.join(str(a) for a in recorded), "recorded in config.json"
    if isinstance(recorded, str):
        return recorded, "recorded in config.json"
    module = f"evaluation.{module_name}"
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        spec = None
    if spec is None:
        return None, f"not recorded in config.json (and no module {module})"
    config_type = _config_type(importlib.import_module(module), config)
    if config_type is None:
        return f"python -m {module}", f"not recorded; {module} has no config dataclass to compare"
    flags = _flags(config_type, config)
    return (shlex.join(["python", "-m", module, *flags]),
            f"rebuilt from config.json: the settings that differ from today's defaults of "
            f"{module}.{config_type.__name__} (the command does not record its argv)")  # fmt: skip


def _config_type(module: Any, config: dict[str, Any]) -> type | None:
    """The dataclass ``*Config`` of ``module`` whose fields cover most keys of ``config``."""
    candidates = [
        v
        for k, v in vars(module).items()
        if k.endswith("Config") and isinstance(v, type) and dataclasses.is_dataclass(v)
    ]
    if not candidates:
        return None
    return max(candidates, key=lambda t: len({f.name for f in dataclasses.fields(t)} & set(config)))


def _flags(config_type: type, config: dict[str, Any]) -> list[str]:
    """tyro flags (``--snake-case``) for the fields of ``config`` that differ from the defaults."""
    flags: list[str] = []
    for f in dataclasses.fields(config_type):
        if f.name not in config:
            continue
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = dataclasses.MISSING
        value = config[f.name]
        if jsonable(default) == value:
            continue
        flag = "--" + f.name.replace("_", "-")
        if isinstance(value, bool):
            flags.append(flag if value else "--no-" + f.name.replace("_", "-"))
        elif isinstance(value, list):
            flags += [flag, *(str(v) for v in value)]
        else:
            flags += [flag, "None" if value is None else str(value)]
    return flags


def _commit(folder: Path, config: dict[str, Any] | None) -> tuple[str | None, str]:
    """The commit that made a folder and where that answer comes from."""
    if config is not None and isinstance(config.get("commit"), str):
        return config["commit"], "recorded in config.json"
    try:
        last = _git(folder, "log", "-1", "--format=%h", "--", ".")
        dirty = _git(folder, "status", "--porcelain", "--", ".")
    except (OSError, subprocess.CalledProcessError):
        return None, "not recorded in config.json, and git cannot tell (not a repository?)"
    if not last:
        return None, "not recorded in config.json, and the folder was never committed"
    source = "not recorded in config.json: the last commit that changed the folder (git log)"
    if dirty:
        source += "; the folder has uncommitted changes since"
    return last, source


def _git(folder: Path, *args: str) -> str:
    done = subprocess.run(["git", *args], cwd=folder, capture_output=True, text=True, check=True)
    return done.stdout.strip()


# ---------------------------------------------------------------------------- Markdown -> HTML

_SEPARATOR_CELL = re.compile(r"^\s*:?-{3,}:?\s*$")


def _cells(line: str) -> list[str]:
    """The cells of one pipe-table row; ``\\|`` is a literal bar."""
    body = line.strip()
    body = body[1:] if body.startswith("|") else body
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", body)]


def _inline(text: str) -> str:
    """Escape ``text`` and render `code` and **bold**."""
    parts = re.split(r"(`[^`]*`)", text)
    out = []
    for part in parts:
        if len(part) >= 2 and part.startswith("`") and part.endswith("`"):
            out.append(f"<code>{html.escape(part[1:-1])}</code>")
        else:
            out.append(re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", html.escape(part)))
    return "".join(out)


def _table_html(header: list[str], separator: list[str], rows: list[list[str]]) -> str:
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

    body = "\n".join(row(r, "td") for r in rows)
    return f"<table>\n<thead>{row(header, 'th')}</thead>\n<tbody>\n{body}\n</tbody>\n</table>"


def markdown_to_html(text: str, heading_offset: int = 0) -> str:
    """HTML of the Markdown subset the ``table.md`` files use: ATX headings (shifted down by
    ``heading_offset`` levels, at most h6), pipe tables (a header row, a ``|---|`` separator
    row, optional ``:`` alignment), paragraphs and inline `code` / **bold**. Other syntax
    is kept as escaped paragraph text."""
    lines = text.splitlines()
    blocks: list[str] = []
    paragraph: list[str] = []

    def flush() -> None:
        if paragraph:
            blocks.append("<p>" + _inline(" ".join(s.strip() for s in paragraph)) + "</p>")
            paragraph.clear()

    i = 0
    while i < len(lines):
        line = lines[i]
        heading = re.match(r"^(#{1,6})\s+(.*?)\s*#*\s*$", line)
        is_table = (line.lstrip().startswith("|") and i + 1 < len(lines)
                    and all(_SEPARATOR_CELL.match(c) for c in _cells(lines[i + 1])))  # fmt: skip
        if not line.strip():
            flush()
        elif heading:
            flush()
            level = min(6, len(heading.group(1)) + heading_offset)
            blocks.append(f"<h{level}>{_inline(heading.group(2))}</h{level}>")
        elif is_table:
            flush()
            header, separator = _cells(line), _cells(lines[i + 1])
            i += 2
            rows = []
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                rows.append(_cells(lines[i]))
                i += 1
            blocks.append(_table_html(header, separator, rows))
            continue
        else:
            paragraph.append(line)
        i += 1
    flush()
    return "\n".join(blocks)


def _shift_headings(text: str, offset: int) -> str:
    """Markdown ``text`` with its ATX headings ``offset`` levels lower (at most ######)."""
    return re.sub(r"^(#{1,6})(?=\s)", lambda m: "#" * min(6, len(m.group(1)) + offset), text,
                  flags=re.MULTILINE)  # fmt: skip


# ---------------------------------------------------------------------------- figures


def _copy_figure(source: Path, target: Path, max_px: int) -> None:
    """``source`` PNG as ``target``: downscaled to ``max_px`` on the long side, RGB if opaque."""
    from PIL import Image

    with Image.open(source) as image:
        image.load()
    if image.mode == "RGBA" and image.getchannel("A").getextrema() == (255, 255):
        image = image.convert("RGB")
    if max(image.size) > max_px:
        image.thumbnail((max_px, max_px), Image.Resampling.LANCZOS)
    with atomic_path(target) as tmp:
        image.save(tmp, format="PNG", compress_level=9)


def _figure_target(folder: ResultFolder, figure: Path) -> str:
    """Where a figure is copied, relative to the report folder (posix)."""
    return f"figures/{folder.name}/{figure.relative_to(folder.path).as_posix()}"


# ---------------------------------------------------------------------------- pages


def _missing(results: Path, folders: list[ResultFolder]) -> list[str]:
    """One line per expected result that the results folder does not hold."""
    lines = []
    for name in EXPECTED:
        if not (results / name).is_dir():
            lines.append(f"{name}: no {results.as_posix()}/{name} folder")
        elif not any(f.tables for f in folders if f.name.split("/")[0] == name):
            lines.append(f"{name}: {results.as_posix()}/{name} holds no table.md")
    return lines


def _config_text(folder: ResultFolder) -> str:
    return json.dumps(folder.config, indent=1)


def _markdown(folders: list[ResultFolder], missing: list[str], intro: str, out: Path) -> str:
    parts = ["# Relightify results", "", intro, ""]
    parts += ["## Missing", ""]
    parts += [f"- {m}" for m in missing] if missing else ["Every expected result is here."]
    parts += ["", "## Contents", ""]
    parts += [f"- [{f.name}](#{_anchor(f.name)})" for f in folders]
    for f in folders:
        parts += ["", f'<a id="{_anchor(f.name)}"></a>', "", f"## {f.name}", ""]
        parts += [f"- Command: `{f.command}` ({f.command_source})" if f.command
                  else f"- Command: {f.command_source}"]  # fmt: skip
        parts += [f"- Commit: `{f.commit}` ({f.commit_source})" if f.commit
                  else f"- Commit: {f.commit_source}"]  # fmt: skip
        if f.notes is not None:
            parts.append(f"- Notes: [README.md]({_relative(f.notes, out)})")
        for table in f.tables:
            parts += ["", _shift_headings(table.read_text().strip(), 2)]
        if f.figures:
            parts += ["", "### Figures", ""]
            for fig in f.figures:
                rel = fig.relative_to(f.path).as_posix()
                parts += [f"![{rel}]({_figure_target(f, fig)})", "", f"*{rel}*", ""]
        if f.config is not None:
            parts += ["", "<details><summary>config.json</summary>", "", "```json",
                      _config_text(f), "```", "", "</details>"]  # fmt: skip
    return "\n".join(parts).rstrip() + "\n"


_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em; }
table { border-collapse: collapse; margin: 1em 0; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; }
thead th { background: #f2f2f2; }
td { font-variant-numeric: tabular-nums; }
figure { margin: 1em 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
code, pre { background: #f6f6f6; }
pre { padding: 0.5em; overflow-x: auto; }
.missing { color: #a00; }
"""


def _html(folders: list[ResultFolder], missing: list[str], intro: str, out: Path) -> str:
    e = html.escape
    parts = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
             "<title>Relightify results</title>", f"<style>{_STYLE}</style>", "</head>",
             "<body>", "<h1>Relightify results</h1>", f"<p>{_inline(intro)}</p>",
             "<h2>Missing</h2>"]  # fmt: skip
    if missing:
        parts += ['<ul class="missing">', *(f"<li>{e(m)}</li>" for m in missing), "</ul>"]
    else:
        parts.append("<p>Every expected result is here.</p>")
    parts += ["<h2>Contents</h2>", "<ul>"]
    parts += [f'<li><a href="#{_anchor(f.name)}">{e(f.name)}</a></li>' for f in folders]
    parts.append("</ul>")
    for f in folders:
        parts += [f'<section id="{_anchor(f.name)}">', f"<h2>{e(f.name)}</h2>", "<ul>"]
        command = (
            f"<code>{e(f.command)}</code> ({e(f.command_source)})"
            if f.command
            else e(f.command_source)
        )
        commit = (
            f"<code>{e(f.commit)}</code> ({e(f.commit_source)})" if f.commit else e(f.commit_source)
        )
        parts += [f"<li>Command: {command}</li>", f"<li>Commit: {commit}</li>"]
        if f.notes is not None:
            parts.append(f'<li>Notes: <a href="{e(_relative(f.notes, out))}">README.md</a></li>')
        parts.append("</ul>")
        for table in f.tables:
            parts.append(markdown_to_html(table.read_text(), heading_offset=2))
        if f.figures:
            parts.append("<h3>Figures</h3>")
            for fig in f.figures:
                rel = fig.relative_to(f.path).as_posix()
                parts += ["<figure>", f'<img src="{e(_figure_target(f, fig))}" alt="{e(rel)}">',
                          f"<figcaption>{e(rel)}</figcaption>", "</figure>"]  # fmt: skip
        if f.config is not None:
            parts += ["<details><summary>config.json</summary>",
                      f"<pre>{e(_config_text(f))}</pre>", "</details>"]  # fmt: skip
        parts.append("</section>")
    parts += ["</body>", "</html>"]
    return "\n".join(parts) + "\n"


def _anchor(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")


def _relative(path: Path, out: Path) -> str:
    return Path(os.path.relpath(path.resolve(), out.resolve())).as_posix()


# ---------------------------------------------------------------------------- command


def run(cfg: ReportConfig) -> Path:
    """Write ``report.html``, ``report.md`` and ``figures/`` into ``cfg.out``; return it."""
    problem = output_folder_problem(cfg.out)
    if problem:
        raise ReportError(problem)
    if not cfg.results.is_dir():
        raise ReportError(f"--results {cfg.results}: not a folder")
    if _is_result_folder(cfg.out):
        raise ReportError(f"--out {cfg.out}: holds a command's table.md or config.json; "
                          "choose a folder of its own")  # fmt: skip
    if cfg.max_figure_px < 16:
        raise ReportError(f"--max-figure-px {cfg.max_figure_px}: expected at least 16")
    folders = find_result_folders(cfg.results, skip=(cfg.out,))
    missing = _missing(cfg.results, folders)

    written = set()
    for f in folders:
        for fig in f.figures:
            target = cfg.out / _figure_target(f, fig)
            _copy_figure(fig, target, cfg.max_figure_px)
            written.add(target.resolve())
    figures_dir = cfg.out / "figures"
    if figures_dir.is_dir():
        for old in figures_dir.rglob("*.png"):
            if old.resolve() not in written:
                old.unlink()

    try:
        head = _git(cfg.results, "log", "-1", "--format=%h")
    except (OSError, subprocess.CalledProcessError):
        head = "unknown"
    intro = (f"Made by `python -m evaluation.report` at commit `{head}` from the saved files of "
             f"`{cfg.results.as_posix()}/` only (nothing recomputed). Figures are copies in "
             f"`figures/`, downscaled to at most {cfg.max_figure_px} px; the README links are "
             "relative to `results/`, so move this folder together with it.")  # fmt: skip
    with atomic_path(cfg.out / "report.md") as tmp:
        tmp.write_text(_markdown(folders, missing, intro, cfg.out))
    with atomic_path(cfg.out / REPORT_PAGE) as tmp:
        tmp.write_text(_html(folders, missing, intro, cfg.out))
    return cfg.out


def main(argv: list[str] | None = None) -> int:
    from uvmaps.cli import cli_main

    def report(_cfg: ReportConfig, out: Path) -> str:
        return f"wrote {out / REPORT_PAGE} and {out / 'report.md'}"

    return cli_main("evaluation.report", ReportConfig, run, report, (ReportError, OSError), argv,
                    __doc__.splitlines()[0])  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
