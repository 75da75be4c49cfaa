"""The README and docs/ hold together: every relative link leads to a file or folder that exists,
and the README stays a landing page. Reads text only (no voxtai import), so it takes milliseconds."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))
README_MAX_LINES = 220

# [text](target) and ![alt](target); the target may carry a "title" after a space.
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*(?:<([^>\n]*)>|([^)\s]+))(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^(```|~~~).*?^\1[^\n]*$", re.S | re.M)
CODE = re.compile(r"`[^`\n]*`")
EXTERNAL = ("http://", "https://", "mailto:")


def links(text: str) -> list[str]:
    """The link targets of a markdown page, outside code blocks and code spans."""
    text = CODE.sub("", FENCE.sub("", text))
    return [angled or plain for angled, plain in LINK.findall(text)]


def test_the_link_pattern_finds_links_and_images_but_not_code():
    text = ("see [a](a.md#part) and ![b](img/b.png \"B\"), [c](https://x.org/y), [d](mailto:m@x.org)\n"
            "`[e](not_a_link.md)`\n```\n[f](neither.md)\n```\n[g [h]](<g h.md>)\n")
    assert links(text) == ["a.md#part", "img/b.png", "https://x.org/y", "mailto:m@x.org", "g h.md"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    missing = []
    for target in links(page.read_text(encoding="utf-8")):
        if target.startswith(EXTERNAL):
            continue
        path = target.split("#", 1)[0]
        if not path:  # a link to an anchor of the same page
            continue
        if not (page.parent / path).exists():
            missing.append(target)
    assert not missing, f"{page.relative_to(ROOT)} links to what does not exist: {missing}"


def test_the_docs_pages_exist():
    assert len(PAGES) > 1, "docs/*.md is missing"


def test_the_readme_is_a_landing_page():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").count("\n")
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines; move the detail into docs/ (at most {README_MAX_LINES})"
