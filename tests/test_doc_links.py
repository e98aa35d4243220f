"""Relative links in the repository's markdown files point at files that exist.

Every tracked ``.md`` file (``git ls-files``; without git, the markdown under the project's
folders) is read, fenced code blocks and inline code are dropped, and each inline link or
image ``[text](target)`` whose target is not a URL or a bare ``#anchor`` must name an existing
file or folder, relative to the file that links it. The history folders' indexes must list
every file in them.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FENCE = re.compile(r"^(```|~~~).*?^\1[^\n]*$", re.MULTILINE | re.DOTALL)
INLINE_CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[[^\]\n]*\]\(\s*([^)\s]+)(?:\s+\"[^\"]*\")?\s*\)")
EXTERNAL = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")
HISTORY_INDEXES = ["docs/history/README.md", "bench/history/README.md"]


def markdown_files() -> list[Path]:
    """The tracked markdown files, or, outside a git checkout, those of the project's folders."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "*.md"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout
        files = [ROOT / line for line in out.splitlines() if line]
    except (OSError, subprocess.CalledProcessError):
        files = [ROOT / "README.md"]
        for folder in ("docs", "bench", "notebooks", "reproduce", "sim", "growsnn_torch"):
            files += sorted((ROOT / folder).rglob("*.md"))
    return [f for f in files if f.is_file()]


def relative_targets(text: str) -> list[str]:
    """The relative link targets of a markdown text, without their #anchors."""
    text = INLINE_CODE.sub("", FENCE.sub("", text))
    targets = []
    for target in LINK.findall(text):
        if EXTERNAL.match(target) or target.startswith("#"):
            continue
        targets.append(target.split("#", 1)[0])
    return targets


def broken_links(path: Path) -> list[str]:
    """``file: target`` for each relative link of ``path`` that names no existing file."""
    text = path.read_text(encoding="utf-8")
    return [
        f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}: {target}"
        for target in relative_targets(text)
        if not (path.parent / target).exists()
    ]


def test_the_link_reader_finds_links_and_images_but_not_code_or_urls():
    text = (
        'See [a](docs/a.md#part) and ![b](img/b.png "title"), not [c](https://x.org/c.md),\n'
        "not [d](#local), not `[e](e.md)`, not\n```\n[f](f.md)\n```\nbut [g](history/).\n"
    )
    assert relative_targets(text) == ["docs/a.md", "img/b.png", "history/"]


def test_a_missing_target_is_reported(tmp_path: Path):
    (tmp_path / "there.md").write_text("x", encoding="utf-8")
    doc = tmp_path / "doc.md"
    doc.write_text("[ok](there.md) [gone](history/gone.md)", encoding="utf-8")
    assert broken_links(doc) == [f"{doc}: history/gone.md"]


def test_the_repository_has_markdown_files_to_check():
    names = {f.relative_to(ROOT).as_posix() for f in markdown_files()}
    assert {"README.md", "docs/results.md", "bench/RESULTS.md", *HISTORY_INDEXES} <= names


def test_every_relative_link_in_the_markdown_files_resolves():
    broken = [link for path in markdown_files() for link in broken_links(path)]
    assert broken == []


@pytest.mark.parametrize("index", HISTORY_INDEXES)
def test_each_history_index_links_every_file_of_its_folder(index: str):
    path = ROOT / index
    linked = {(path.parent / t).resolve() for t in relative_targets(path.read_text("utf-8"))}
    files = {f.resolve() for f in path.parent.glob("*.md") if f != path}
    assert files, f"{index}: the folder holds no history file"
    assert sorted(f.name for f in files - linked) == []
