"""CI runs the README's test command, and that command fails when a test fails."""

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    commands = re.findall(r"^make (\w+)\s+#", readme, flags=re.M)
    assert commands[:2] == ["report", "test"]
    ci = (ROOT / ".ci" / "run").read_text()
    assert "set -euo pipefail" in ci
    assert re.search(r"^exec make test\b", ci, flags=re.M)


def test_make_test_fails_when_pytest_fails():
    # Selecting no test makes pytest exit 5; make must pass that failure on.
    out = subprocess.run(["make", "-s", "test", "PYTEST_ARGS=tests/test_parameters.py -k "
                          "no_such_test_exists"], cwd=ROOT, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode != 0
