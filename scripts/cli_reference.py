"""Write ``docs/cli.md``, the flags of every command, from the commands' own ``--help``.

    python scripts/cli_reference.py            # (re)write docs/cli.md  (``make docs``)
    python scripts/cli_reference.py --check    # exit 1 when docs/cli.md is not what --help says

Each command in :data:`COMMANDS` runs once as ``COLUMNS=100 python -m MODULE [SUBCOMMAND]
--help`` from the repository root; what it prints is written verbatim into a ``text`` block,
with two edits: the usage line names the command as a user types it (``python -m MODULE``, not
the module's file), and this checkout's absolute path is taken out (a default such as
``--envmaps``' folder then reads ``envmaps``, and the box it stands in is padded back to its
width). ``tests/test_docs.py`` regenerates the page and compares it with
the committed one word for word (:func:`words`: the box drawing and the line wrapping are the
help formatter's rendering, which depends on the length of that path), so a flag, a default or
a help line that changes without ``make docs`` fails the test suite.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "cli.md"
COLUMNS = 100

COMMANDS: list[tuple[str, tuple[str, ...], str]] = [
    # (module, subcommand arguments, the job it does: the README's section)
    ("datagen.render_uv", (), "Make a dataset"),
    ("datagen.preview", (), "Make a dataset"),
    ("datagen.variety", (), "Make a dataset"),
    ("datagen.preview_faces", (), "Use your own faces"),
    ("datagen.demo", (), "Make a dataset"),
    ("datagen.build_face_model", (), "Use your own faces"),
    ("datagen.skin_spectral", (), "Use your own faces"),
    ("envmaps.generate", (), "Use your own environment maps"),
    ("relightify.train", (), "Train"),
    ("relightify.train", ("autoencoders",), "Train"),
    ("relightify.train", ("diffusion",), "Train"),
    ("relightify.sample", (), "Complete a texture, sample the prior"),
    ("relightify.reconstruct", (), "Reconstruct a photo"),
    ("relightify.view", (), "Reconstruct a photo"),
    ("evaluation.multipie_table", (), "Evaluate"),
    ("evaluation.reflectance_psnr", (), "Evaluate"),
    ("evaluation.relit", (), "Evaluate"),
    ("evaluation.identity", (), "Evaluate"),
    ("evaluation.prior_checks", (), "Evaluate"),
    ("evaluation.ablation", (), "Evaluate"),
    ("evaluation.compare", (), "Evaluate"),
    ("evaluation.report", (), "Evaluate"),
    ("mitsuba_backend", (), "Troubleshooting"),
]

_BOX = "╭╮╰╯│─•"


def command_line(module: str, sub: tuple[str, ...]) -> str:
    """The command whose output a section holds, as a user types it."""
    return " ".join([f"COLUMNS={COLUMNS} python -m {module}", *sub, "--help"])


def help_text(module: str, sub: tuple[str, ...] = (), python: str = sys.executable) -> str:
    """What ``python -m module *sub --help`` prints, run from the repository root, with the
    checkout's absolute path taken out. Raises ``RuntimeError`` (with its stderr) when the
    command does not exit 0."""
    env = {**os.environ, "COLUMNS": str(COLUMNS), "LINES": "50", "NO_COLOR": "1",
           "TERM": "dumb", "PYTHONWARNINGS": "ignore"}  # fmt: skip
    env.pop("FORCE_COLOR", None)
    done = subprocess.run([python, "-m", module, *sub, "--help"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    if done.returncode != 0:
        raise RuntimeError(f"{command_line(module, sub)} exited {done.returncode}:\n"
                           f"{done.stderr[-2000:]}")  # fmt: skip
    usage = re.compile(r"^usage: \S+", re.MULTILINE)
    return relative_paths(usage.sub(f"usage: python -m {module}", done.stdout, count=1))


def relative_paths(text: str, root: Path = ROOT) -> str:
    """``text`` with ``root/`` and ``root`` written as relative paths; a box line (``│ ...
    │``) that got shorter is padded back to its width before its closing bar."""
    lines = []
    for line in text.rstrip().splitlines():
        new = line.replace(f"{root}/", "").replace(str(root), ".")
        if new != line and new.endswith("│") and len(new) < len(line):
            new = new[:-1].rstrip().ljust(len(line) - 1) + "│"
        lines.append(new.rstrip())
    return "\n".join(lines) + "\n"


def anchor(module: str, sub: tuple[str, ...]) -> str:
    """The Markdown heading anchor of a command's section (GitHub's rule)."""
    title = " ".join(["python -m", module, *sub]).lower()
    return re.sub(r"[^a-z0-9 _-]", "", title).replace(" ", "-")


def generate(python: str = sys.executable, workers: int = 2) -> str:
    """The whole of ``docs/cli.md``."""
    with ThreadPoolExecutor(max_workers=workers) as pool:
        texts = list(pool.map(lambda c: help_text(c[0], c[1], python), COMMANDS))
    head = [
        "# Command reference",
        "",
        "<!-- Generated by scripts/cli_reference.py (`make docs`) from each command's --help;",
        "     do not edit: tests/test_docs.py fails when this page and the commands disagree. -->",
        "",
        "Every command of the toolkit with its flags, exactly as its `--help` prints them. Run",
        "from the repository root with the virtual environment's Python (`.venv/bin/python`, or",
        "`source .venv/bin/activate`). The user guide is [README.md](../README.md); each command's",
        "job is described in the section named beside it.",
        "",
        "| command | job (README section) |",
        "|---|---|",
    ]
    for module, sub, job in COMMANDS:
        name = " ".join([module, *sub])
        head.append(f"| [`{name}`](#{anchor(module, sub)}) | {job} |")
    body = []
    for (module, sub, _job), text in zip(COMMANDS, texts, strict=True):
        body += [
            "",
            f"## python -m {' '.join([module, *sub])}",
            "",
            "```sh",
            command_line(module, sub),
            "```",
            "",
            "```text",
            text.rstrip(),
            "```",
        ]
    return "\n".join(head + body) + "\n"


def words(markdown: str) -> list[str]:
    """The page's words in order, box drawing dropped and whitespace ignored: what two
    renderings of the same ``--help`` texts share whatever their line wrapping."""
    return markdown.translate({ord(c): " " for c in _BOX}).split()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT, help="the page to write (docs/cli.md)")
    parser.add_argument(
        "--check", action="store_true", help="exit 1 when --out is not what --help prints"
    )
    args = parser.parse_args(argv)
    text = generate()
    if args.check:
        current = args.out.read_text() if args.out.is_file() else ""
        if words(current) != words(text):
            print(f"cli_reference: {args.out} is out of date: run make docs", file=sys.stderr)
            return 1
        print(f"cli_reference: {args.out} matches {len(COMMANDS)} commands' --help")
        return 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"cli_reference: wrote {args.out} ({len(COMMANDS)} commands)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
