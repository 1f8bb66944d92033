"""No unused imports, undefined names or dead assignments (pyflakes) anywhere in the tree."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_pyflakes_clean():
    p = subprocess.run([sys.executable, "-m", "pyflakes", "swarm", "agents", "fusion", "logs",
                        "tests"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout == "", p.stdout + p.stderr
