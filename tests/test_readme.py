import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
PAGES = sorted((ROOT / "docs").glob("*.md"))
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def _sh_blocks(text: str) -> list[str]:
    return re.findall(r"```sh\n(.*?)\n```", text, re.S)


def test_ci_runs_exactly_the_readme_test_command():
    blocks = _sh_blocks(README)
    install_run, install_test = blocks[0], blocks[1]
    assert install_run.endswith("stribeck serve")
    assert install_test in (ROOT / ".ci" / "run").read_text().splitlines()


def test_readme_is_short_and_the_docs_home_gives_its_two_commands():
    assert len(README.splitlines()) <= 200, "the README is the door; the rest goes to docs/"
    assert _sh_blocks((ROOT / "docs" / "index.md").read_text())[:2] == _sh_blocks(README)[:2]


def test_relative_links_and_images_resolve():
    """What GitHub shows: every relative link of the README and the pages names a file."""
    broken = []
    for page in [ROOT / "README.md", *PAGES]:
        for target in LINK.findall(page.read_text()):
            path = target.split("#", 1)[0]
            if path and "://" not in path and not (page.parent / path).exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}")
    assert not broken, f"links to nothing: {broken}"


def test_every_page_is_in_the_nav():
    nav = re.findall(r"^\s+- [^:\n]+: (\S+\.md)$", (ROOT / "mkdocs.yml").read_text(), re.M)
    assert sorted(nav) == sorted(p.name for p in PAGES)
    linked = {t.removeprefix("docs/").split("#")[0] for t in LINK.findall(README)}
    assert {p.name for p in PAGES} <= linked, "the README links every page"


def test_the_site_builds_strict(tmp_path):
    """As .ci/run builds it: a broken link, anchor, image or snippet is an error."""
    pytest.importorskip("material", reason="the docs extra: pip install -e '.[docs]'")
    out = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path / "site")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
        timeout=120,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert "stribeck serve [--host 127.0.0.1]" in (tmp_path / "site" / "cli" / "index.html").read_text()
