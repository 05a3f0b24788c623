"""The documentation site builds without a broken link or reference, and its examples run.

A fenced code block directly after the line ``<!-- example -->`` in a page
under ``docs/`` is executed here: ``python`` blocks with this interpreter,
``sh`` blocks with bash and ``.venv/bin`` first on ``PATH``, each in a fresh
temporary directory (the blocks of one page share it, in page order, so a
later block can read what an earlier one wrote). A block that fails fails
its test, so the site cannot drift from the code.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
MARK = "<!-- example -->"
BLOCK = re.compile(re.escape(MARK) + r"\s*\n```(python|sh)\n(.*?)\n```", re.DOTALL)


def examples() -> list[tuple[str, list[tuple[str, str]]]]:
    pages = []
    for page in sorted(DOCS.rglob("*.md")):
        blocks = BLOCK.findall(page.read_text())
        if blocks:
            pages.append((str(page.relative_to(DOCS)), blocks))
    return pages


def environment() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["NO_MKDOCS_2_WARNING"] = "1"
    return env


def test_the_site_builds_strictly(tmp_path):
    result = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet",
                             "--site-dir", str(tmp_path / "site")],
                            cwd=ROOT, env=environment(), capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    assert (tmp_path / "site" / "index.html").is_file()
    assert (tmp_path / "site" / "reference" / "cli" / "index.html").is_file()
    for page in ("simulator", "scenes", "waveforms", "ensemble", "orbits", "fit", "twin", "recording",
                 "control"):
        html = (tmp_path / "site" / "api" / page / "index.html").read_text()
        assert "doc-heading" in html, f"api/{page}: no object documented"
        assert not re.search(r":(class|func|meth|mod|attr|data):<code>", html), f"api/{page}: a raw Sphinx role"
    assert "Unreleased" in (tmp_path / "site" / "changelog" / "index.html").read_text()
    from mcdea_sim import interface
    page = (tmp_path / "site" / "reference" / "ros-interface" / "index.html").read_text()
    for name in [t.name for t in interface.TOPICS] + [s.name for s in interface.SERVICES]:
        assert f"<code>{name}</code>" in page, f"{name} missing from the ROS interface reference"
    import yaml
    page = (tmp_path / "site" / "reference" / "node-parameters" / "index.html").read_text()
    for config in sorted((ROOT / "config").glob("*.yaml")):
        for name in yaml.safe_load(config.read_text())["/**"]["ros__parameters"]:
            assert f"<code>{name}</code>" in page, f"{config.name}: {name} missing from the node parameters"


def test_every_marker_is_followed_by_a_block():
    for page in DOCS.rglob("*.md"):
        text = page.read_text()
        assert text.count(MARK) == len(BLOCK.findall(text)), f"{page}: a {MARK} without a python/sh block"


@pytest.mark.parametrize("page,blocks", examples(), ids=[page for page, _ in examples()])
def test_the_examples_of_a_page_run(page, blocks, tmp_path):
    env = environment()
    for number, (language, code) in enumerate(blocks, 1):
        command = [sys.executable, "-c", code] if language == "python" else ["bash", "-euo", "pipefail", "-c", code]
        result = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True,
                                timeout=600, check=False)
        assert result.returncode == 0, (f"{page}, example {number} ({language}) failed:\n{code}\n"
                                        f"--- stdout\n{result.stdout}\n--- stderr\n{result.stderr}")
