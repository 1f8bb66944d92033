import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


@pytest.fixture
def swarm_cmd():
    """The CLI as a subprocess argv prefix (the installed console script's entry point)."""
    return [sys.executable, "-m", "swarm.cli"]
