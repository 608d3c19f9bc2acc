"""The README stays one screen, the docs pages name only paths that exist, and every page is linked.

Plain text checks: no torch, warp or project imports, so the file runs in well under a second."""

from __future__ import annotations

import glob
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
# Pages whose paths are checked: the README, this project's docs pages and the shipped checkpoints'
# description. docs/tasks/ and docs/failure_study/ are task studies kept by their own authors; they
# only have to be reachable.
CHECKED_PAGES = [README, ROOT / "examples" / "checkpoints" / "README.md",
                 *sorted(DOCS.glob("*.md")), *sorted((DOCS / "results").glob("*.md"))]
TOP_LEVEL = {path.name for path in ROOT.iterdir()} - {".git"}

FENCE = re.compile(r"^```.*?^```", re.M | re.S)
LINK = re.compile(r"\]\(([^)\s]+)\)")
INLINE_CODE = re.compile(r"`([^`\n]+)`")
BRACES = re.compile(r"\{([^{}]*)\}")


def _relative(page: Path) -> str:
    return str(page.relative_to(ROOT))


def _links(page: Path, anchors: bool = False) -> list[str]:
    """Markdown link and image targets that point into the repository, without their anchors
    (with them, ``#anchor`` alone meaning this page, when ``anchors``)."""
    targets = []
    for target in LINK.findall(FENCE.sub("", page.read_text())):
        if re.match(r"^[a-z]+:", target):
            continue
        if anchors:
            targets.append(target if "#" in target else "")
        elif not target.startswith("#"):
            targets.append(target.split("#", 1)[0])
    return [target for target in targets if target]


def _slugs(page: Path) -> set[str]:
    """GitHub's anchors of a page's headings: lower case, punctuation dropped, spaces to dashes."""
    headings = re.findall(r"^#+ (.+)$", FENCE.sub("", page.read_text()), re.M)
    return {re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-") for heading in headings}


def _expand(word: str) -> list[str]:
    """``a.{csv,png}`` -> ``a.csv``, ``a.png``; ``a{,_b}.csv`` -> ``a.csv``, ``a_b.csv``."""
    match = BRACES.search(word)
    if match is None:
        return [word]
    return [expanded for option in match.group(1).split(",")
            for expanded in _expand(word[:match.start()] + option + word[match.end():])]


def _code_paths(page: Path) -> list[str]:
    """Words of inline code that name a file or folder of the repository, from its root.

    A word counts when its first part is a top-level entry of the repository and its last part has
    an extension or it ends in ``/``; templates (``<task>``) and Gymnasium ids
    (``newton_tasks/OrbitalNavigation-v0``) do not count."""
    paths = []
    for code in INLINE_CODE.findall(FENCE.sub("", page.read_text())):
        for word in code.split():
            word = word.strip("[](),;:'\"")
            if "<" in word or "..." in word or "=" in word or word.startswith(("-", "~", "/")):
                continue
            parts = word.split("/")
            if parts[0] not in TOP_LEVEL or (len(parts) == 1 and "." not in word):
                continue
            if not (word.endswith("/") or "." in parts[-1]):
                continue
            paths.extend(_expand(word))
    return paths


def _exists(path: Path) -> bool:
    if any(char in str(path) for char in "*?"):
        return bool(glob.glob(str(path)))
    if path.exists():
        return True
    # ``experiments/tasks.TASK_OPTIONS``: an attribute of a module.
    module, _, attribute = path.name.rpartition(".")
    return bool(module) and attribute.isidentifier() and (path.parent / f"{module}.py").exists()


def test_the_readme_is_one_screen():
    text = README.read_text()
    assert len(text.splitlines()) <= 200, f"README.md has {len(text.splitlines())} lines, at most 200"
    assert len(text) <= 15_000, f"README.md has {len(text)} characters, at most 15,000"


def test_the_readme_keeps_the_ci_markers_each_followed_by_a_command():
    lines = README.read_text().splitlines()
    for marker in ("<!-- ci: tests -->", "<!-- ci: slow tests -->"):
        assert lines.count(marker) == 1, marker
        at = lines.index(marker)
        assert lines[at + 1] == "```bash" and "python3 -m pytest tests" in lines[at + 2], marker


@pytest.mark.parametrize("page", CHECKED_PAGES, ids=_relative)
def test_every_link_of_a_page_points_at_a_file_that_exists(page):
    missing = [target for target in _links(page) if not _exists((page.parent / target).resolve())]
    assert not missing, f"{_relative(page)} links to missing {missing}"


@pytest.mark.parametrize("page", CHECKED_PAGES, ids=_relative)
def test_every_link_to_a_heading_finds_it(page):
    missing = []
    for target in _links(page, anchors=True):
        path, anchor = target.split("#", 1)
        linked = (page.parent / path).resolve() if path else page
        if linked.suffix == ".md" and anchor not in _slugs(linked):
            missing.append(target)
    assert not missing, f"{_relative(page)} links to missing headings {missing}"


@pytest.mark.parametrize("page", CHECKED_PAGES, ids=_relative)
def test_every_repository_path_a_page_names_exists(page):
    missing = [path for path in _code_paths(page) if not _exists(ROOT / path)]
    assert not missing, f"{_relative(page)} names missing {missing}"


def test_every_docs_page_is_reachable_from_the_readme():
    reached, queue = set(), [README.resolve()]
    while queue:
        page = queue.pop()
        if page in reached or not page.is_file():
            continue
        reached.add(page)
        for target in _links(page):
            linked = (page.parent / target).resolve()
            if linked.is_dir():
                linked = linked / "README.md"
            if linked.suffix == ".md":
                queue.append(linked)
    unlinked = sorted(_relative(page) for page in DOCS.rglob("*.md") if page.resolve() not in reached)
    assert not unlinked, f"no page links to {unlinked}"


def test_docs_holds_pages_at_its_top_and_data_in_subfolders():
    loose = sorted(path.name for path in DOCS.iterdir() if path.is_file() and path.suffix != ".md")
    assert not loose, f"data files at the top of docs/: {loose}"


def test_the_checker_finds_paths_and_links():
    # The two extractors on a page of known content, so that a regex that matches nothing fails here.
    page = DOCS / "results" / "pretraining.md"
    assert "../../examples/checkpoints/README.md" in _links(page)
    assert "docs/results/pretraining/pretrain_Screwdriving-v0_cpu.csv" in _code_paths(page)
    assert "experiments/tasks.py" in _code_paths(page)
    assert _exists(ROOT / "experiments/tasks.TASK_OPTIONS") and not _exists(ROOT / "docs/nothing.md")
    assert "on-the-pointreach-toy" in _slugs(DOCS / "results" / "paper_comparison.md")
    assert "../newton_tasks.md#reference-scores" in _links(DOCS / "results" / "README.md", anchors=True)
