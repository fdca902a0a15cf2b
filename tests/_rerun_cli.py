"""The ``rerun`` executable, for the tests that run it (``rerun rrd verify`` / ``rerun rrd print``).

rerun-sdk installs its console script ``rerun`` in the interpreter's bin folder; CI (``pip install -e
".[dev]"``) may run pytest with that folder off PATH, so it is looked for beside ``sys.executable`` too. Only
the tests marked ``needs_rerun_cli`` skip when it is missing; the rest of a module runs everywhere.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest


def rerun_executable() -> str | None:
    """The ``rerun`` CLI on PATH, else beside this interpreter (the bin folder of its venv or prefix)."""
    return shutil.which("rerun") or shutil.which("rerun", path=str(Path(sys.executable).parent))


RERUN_CLI = rerun_executable()
needs_rerun_cli = pytest.mark.skipif(
    RERUN_CLI is None, reason="the rerun CLI (rerun-sdk's console script) is neither on PATH nor beside python"
)
