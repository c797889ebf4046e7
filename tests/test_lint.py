"""``ruff check`` on the package (its configuration in pyproject.toml; docs/architecture.md#code-style),
so a lint error fails ``make test`` like any other test. ruff is in the ``test`` extra."""

from __future__ import annotations

import subprocess
import sys

from conftest import ROOT


def ruff(*args: str, source: str | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", *args], input=source,
                          capture_output=True, text=True, cwd=ROOT)


def test_the_package_passes_ruff():
    result = ruff("gazefg")
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_lint_check_can_fail():
    """The project's configuration reports what it is meant to: an unused import (F401), imports out
    of order (I001), a line over the limit (E501) and a loop variable bound late (B023)."""
    source = ("import sys\nimport os\n\n\nX = " + "1 + " * 40 + "1\n\n"
              "def f(xs):\n    return [lambda: x for x in xs]\n")
    result = ruff("--output-format", "concise", "--stdin-filename", "gazefg/_lint_probe.py", "-", source=source)
    assert result.returncode == 1
    for code in ("F401", "I001", "E501", "B023"):
        assert code in result.stdout, result.stdout


#: Files reflowed to the 100-column convention (docs/architecture.md#code-style); they stay there.
#: A file joins the list when it is reflowed (``ruff check --select E501`` with the 100 limit passes).
REFLOWED = [
    "gazefg/__init__.py", "gazefg/__main__.py", "gazefg/_version.py", "gazefg/cli.py",
    "gazefg/reporting/__init__.py", "gazefg/reporting/bullet.py", "gazefg/reporting/compare.py",
    "gazefg/reporting/figures.py", "gazefg/reporting/results.py", "gazefg/reporting/tables.py",
    "gazefg/steptable.py",
]


def test_the_reflowed_files_keep_to_100_columns():
    result = ruff("--select", "E501", "--config", "lint.pycodestyle.max-line-length=100", *REFLOWED)
    assert result.returncode == 0, result.stdout + result.stderr
