"""The docs: every internal link of README.md and docs/*.md resolves (file and heading), the
architecture page's diagram is the code's real imports, and the README stays a page."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAYERS = ("maps", "robot", "sim", "localization", "behaviors", "tools")

FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
HEADING = re.compile(r"^#{1,6}\s+(.*?)\s*#*\s*$", re.MULTILINE)


def slug(heading: str) -> str:
    """A heading's anchor as Python-Markdown's toc (mkdocs) makes it: text without markup,
    lower case, characters other than word characters, spaces and hyphens dropped, spaces to hyphens."""
    text = re.sub(r"[`*_]", "", re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading))
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def anchors(path: Path) -> set[str]:
    return {slug(h) for h in HEADING.findall(FENCE.sub("", path.read_text()))}


def broken_links(path: Path) -> list[str]:
    """Each relative link or image of the Markdown file ``path`` whose file or heading is missing."""
    text = CODE.sub("", FENCE.sub("", path.read_text()))
    problems = []
    for target in LINK.findall(text):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):      # http:, https:, mailto:: not ours to check
            continue
        file, _, anchor = target.partition("#")
        resolved = (path.parent / file).resolve() if file else path
        if not resolved.exists():
            problems.append(f"{path.name}: {target}: no file {resolved}")
        elif anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
            problems.append(f"{path.name}: {target}: no heading '#{anchor}' in {resolved.name}")
    return problems


def pages() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.mark.parametrize("page", pages(), ids=lambda p: p.name)
def test_internal_links_resolve(page):
    assert broken_links(page) == []


def test_the_link_checker_finds_broken_links(tmp_path):
    (tmp_path / "b.md").write_text("# The other page\n\n## A section: `x` here\n")
    (tmp_path / "pic.png").write_bytes(b"")
    (tmp_path / "a.md").write_text(
        "# A\n\n[ok](b.md) [ok too](b.md#a-section-x-here) ![pic](pic.png) [web](https://example.org/x)\n"
        "[self](#a) `[in code](nowhere.md)`\n\n```\n[in a fence](nowhere.md)\n```\n"
        "[gone](missing.md) [no heading](b.md#nope) ![no picture](gone.png)\n")
    problems = broken_links(tmp_path / "a.md")
    assert [p.split(":")[1].strip() for p in problems] == ["missing.md", "b.md#nope", "gone.png"]


def test_every_docs_page_is_linked_from_the_readme_and_the_site_nav():
    readme = (ROOT / "README.md").read_text()
    nav = (ROOT / "mkdocs.yml").read_text()
    for page in sorted((ROOT / "docs").glob("*.md")):
        if page.name != "index.md":
            assert f"(docs/{page.name}" in readme, f"README.md does not link docs/{page.name}"
        assert f": {page.name}\n" in nav, f"mkdocs.yml's nav lacks {page.name}"


def imports_of(layer: str) -> set[str]:
    """The other layers that the folder ``layer`` imports anywhere (lazy imports in functions too)."""
    found = set()
    for source in (ROOT / layer).rglob("*.py"):
        for node in ast.walk(ast.parse(source.read_text(), str(source))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else [])
            for name in names:
                parts = name.split(".")
                if parts[0] == "beliefbot" and len(parts) > 1 and parts[1] in LAYERS and parts[1] != layer:
                    found.add(parts[1])
    return found


def test_the_architecture_diagram_is_the_codes_imports():
    page = (ROOT / "docs" / "architecture.md").read_text()
    diagram = re.search(r"```mermaid\n(.*?)```", page, re.DOTALL).group(1)
    drawn = set(re.findall(r"^\s*(\w+)\s*-->\s*(\w+)\s*$", diagram, re.MULTILINE))
    real = {(layer, other) for layer in LAYERS for other in imports_of(layer)}
    assert drawn == real, f"drawn, not imported: {sorted(drawn - real)}; imported, not drawn: {sorted(real - drawn)}"
    # the table beside it says the same
    for layer in LAYERS[:-1]:
        row = re.search(rf"^\| `{layer}/` \| ([^|]*) \|", page, re.MULTILINE).group(1)
        listed = set() if row.strip() == "none" else {w.strip() for w in row.split(",")}
        assert listed == imports_of(layer), layer


def test_the_readme_is_a_page():
    assert len((ROOT / "README.md").read_text().splitlines()) <= 200
