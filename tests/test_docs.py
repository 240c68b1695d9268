"""The documentation: docs/cli.md is what the commands' --help prints, every relative link of
the guide and the reference resolves, and the user guide stays a guide."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted([ROOT / "README.md", ROOT / "CHANGELOG.md", *(ROOT / "docs").glob("*.md")])
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)


def _cli_reference():
    path = ROOT / "scripts" / "cli_reference.py"
    spec = importlib.util.spec_from_file_location("cli_reference", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _links(page: Path) -> list[str]:
    """The link targets of a Markdown page, code blocks and inline code left out."""
    text = FENCE.sub("", page.read_text())
    text = re.sub(r"`[^`\n]*`", "", text)
    return LINK.findall(text)


def _anchors(page: Path) -> set[str]:
    """The heading anchors of a Markdown page, by GitHub's rule (lower case, punctuation
    dropped, spaces to hyphens, a repeated heading numbered from -1)."""
    seen: dict[str, int] = {}
    anchors = set()
    for line in FENCE.sub("", page.read_text()).splitlines():
        heading = re.match(r"#{1,6}\s+(.*)", line)
        if not heading:
            continue
        slug = re.sub(r"[^\w\- ]", "", heading.group(1).strip().lower()).replace(" ", "-")
        anchors.add(slug if slug not in seen else f"{slug}-{seen[slug]}")
        seen[slug] = seen.get(slug, 0) + 1
    return anchors


def test_the_pages_exist() -> None:
    names = {p.relative_to(ROOT).as_posix() for p in PAGES}
    for name in ("README.md", "CHANGELOG.md", "docs/cli.md", "docs/protocol.md"):
        assert name in names


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_resolves(page: Path) -> None:
    broken = []
    for target in _links(page):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
            continue
        path, _, fragment = target.partition("#")
        file = (page.parent / path).resolve() if path else page
        if not file.exists():
            broken.append(f"{target} (no such file)")
        elif fragment and file.suffix == ".md" and fragment not in _anchors(file):
            broken.append(f"{target} (no heading #{fragment} in {file.name})")
    assert not broken, f"{page.relative_to(ROOT)}: broken links: {broken}"


def test_anchor_rule_on_known_headings(tmp_path) -> None:
    page = tmp_path / "p.md"
    page.write_text("# Make a dataset\n## python -m datagen.render_uv\n## Make a dataset\n"
                    "```\n# not a heading\n```\n")  # fmt: skip
    assert _anchors(page) == {"make-a-dataset", "python--m-datagenrender_uv", "make-a-dataset-1"}


def test_the_guide_is_short_and_speaks_of_the_product() -> None:
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 600
    history = re.compile(r"issue ?#?[0-9]+|until|20[0-9]{2}-[0-9]{2}", re.IGNORECASE)
    assert not history.findall(readme)
    for page in (ROOT / "docs").glob("*.md"):
        found = re.findall(r"issue ?#?[0-9]+|20[0-9]{2}-[0-9]{2}-[0-9]{2}", page.read_text(),
                           re.IGNORECASE)  # fmt: skip
        assert not found, f"{page.name}: {found}"


def test_cli_reference_is_what_the_commands_print() -> None:
    """Regenerate docs/cli.md from every command's --help and compare it word for word with the
    committed page (``make docs`` rewrites it)."""
    ref = _cli_reference()
    generated = ref.generate(python=sys.executable)
    committed = (ROOT / "docs" / "cli.md").read_text()
    assert ref.words(committed) == ref.words(generated), "docs/cli.md is out of date: make docs"


def test_cli_reference_takes_the_checkout_path_out(tmp_path) -> None:
    ref = _cli_reference()
    root = Path("/some/checkout")
    box = "│ --envmaps PATH  (default: /some/checkout/envmaps)        │"
    out = ref.relative_paths(f"usage: x\n{box}\nrebuild /some/checkout/a.npz\n", root)
    lines = out.splitlines()
    assert lines[1] == "│ --envmaps PATH  (default: envmaps)" + " " * 23 + "│"
    assert len(lines[1]) == len(box)
    assert lines[2] == "rebuild a.npz"
    assert ref.words("│ a  b\n c │") == ["a", "b", "c"]
