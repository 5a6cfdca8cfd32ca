"""The docs hold together: every relative link and #anchor in README.md and docs/*.md resolves, and the README
stays a front door."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _slug(heading: str) -> str:
    """GitHub's anchor rule: lower case, punctuation other than - and _ dropped, spaces to -."""
    h = re.sub(r"[`*]", "", heading.strip().lower())
    return "".join(c for c in h if c.isalnum() or c in " -_").replace(" ", "-")


def _prose(path: Path) -> str:
    return re.sub(r"```.*?```", "", path.read_text(encoding="utf-8"), flags=re.S)


def _anchors(path: Path) -> set:
    return {_slug(line.lstrip("#")) for line in _prose(path).splitlines() if line.startswith("#")}


def test_every_relative_link_resolves():
    broken = []
    for page in PAGES:
        for link in re.findall(r"\]\(([^)\s]+)\)", _prose(page)):
            if re.match(r"[a-z]+:", link):
                continue
            target, _, frag = link.partition("#")
            path = (page.parent / target).resolve() if target else page
            if not path.exists():
                broken.append(f"{page.name}: {link}")
            elif frag and path.suffix == ".md" and frag not in _anchors(path):
                broken.append(f"{page.name}: #{frag}")
    assert not broken


def test_every_docs_page_is_linked_from_the_readme():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert [p.name for p in PAGES[1:] if f"docs/{p.name}" not in readme] == []


def test_readme_is_a_front_door():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    quick = text.split("## Quick start", 1)[1].split("```")[1]
    commands = [c for c in quick.splitlines() if c.strip() and not c.startswith("bash")]
    assert len(commands) == 2 and "python -m sweep" in commands[0] and "pytest" in commands[1]
    assert "pytest -q tests" in (ROOT / ".ci" / "run").read_text()  # CI runs the README's test command


TOP = ("binpick_core", "tasks", "results", "sweep", "conf", "tests", "benchmarks", "docs", ".ci")


def test_every_backticked_repository_path_exists():
    """A path the docs name in backticks (`binpick_core/…`, `tests/…`) is in the tree: docs do not drift from the
    code. ``<placeholders>``, globs and paths under a sweep's own folder are not repository paths."""
    missing = []
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for ref in re.findall(r"`([^`\s]+)`", text):
            path = ref.split("::")[0].split(":")[0].rstrip(".,;")
            if path.split("/")[0] not in TOP or "/" not in path or re.search(r"[<>*{}$]", path):
                continue
            if not (ROOT / path).exists():
                missing.append(f"{page.name}: {ref}")
    assert not missing, missing
