"""The documentation site builds strict (warnings, broken internal links and anchors are errors),
with the CLI and REST API references generated from the code."""

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_the_site_builds_strict_with_generated_references(tmp_path):
    env = os.environ | {"NO_MKDOCS_2_WARNING": "1", "PYTHONPATH": str(REPO)}
    result = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path)],
                            cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    cli = (tmp_path / "reference" / "cli" / "index.html").read_text()
    assert "copilot demo" in cli and "--mode" in cli
    api = (tmp_path / "reference" / "api" / "index.html").read_text()
    assert "/skills" in api and "/session" in api
    assert (tmp_path / "reference" / "openapi.json").stat().st_size > 1000
