"""Start-up: the commands that need no compiled kernel import neither numba
nor llvmlite (issue 37: importing numba alone is most of a second).

Each command runs in a fresh interpreter (``mcdea_sim.cli.main``) that then
prints which of the heavy modules it imported.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

HEAVY = ("numba", "llvmlite")

PROBE = f"""
import contextlib, io, json, sys
from mcdea_sim import cli
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    try:
        code = cli.main(sys.argv[1:])
    except SystemExit as exc:
        code = exc.code
print(json.dumps({{"code": code, "imported": [m for m in {HEAVY!r} if m in sys.modules]}}))
"""


def imported_by(argv: list[str], tmp_path) -> dict:
    env_cache = {"MCDEA_SIM_KERNEL_CACHE": str(tmp_path / "cache")}
    out = subprocess.run([sys.executable, "-c", PROBE, *argv], check=True, capture_output=True,
                         text=True, env={**os.environ, **env_cache}, timeout=600)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("argv", [
    ["--help"],
    ["--version"],
    ["scenes"],
    ["run", "paper_case_a", "--duration", "x"],       # an argument error: refused before any work
    ["run", "--help"],
])
def test_commands_that_compile_nothing_import_no_numba(argv, tmp_path):
    result = imported_by(argv, tmp_path)
    assert result["imported"] == [], f"mcdea-sim {' '.join(argv)} imported {result['imported']}"
    assert result["code"] in (0, 2)


@pytest.mark.xfail(strict=True, reason="equilibrium still evaluates the compiled right-hand "
                   "side (a pure-Python evaluation of the generated source is the next step)")
def test_equilibrium_imports_no_numba(tmp_path):
    result = imported_by(["equilibrium", "paper_case_a"], tmp_path)
    assert result["code"] == 0
    assert result["imported"] == []


def test_the_version_is_one_across_the_package(capsys):
    """``mcdea-sim --version``, the installed distribution and package.xml
    carry the one version of mcdea_sim/__init__.py."""
    import importlib.metadata
    import re
    from pathlib import Path

    import mcdea_sim
    from mcdea_sim import cli
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"mcdea-sim {mcdea_sim.__version__}"
    assert importlib.metadata.version("mcdea_ros") == mcdea_sim.__version__
    xml = (Path(__file__).parent.parent / "package.xml").read_text()
    assert re.search(r"<version>([^<]+)</version>", xml).group(1) == mcdea_sim.__version__
