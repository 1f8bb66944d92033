"""No unused imports, undefined names or dead assignments (pyflakes) anywhere in the tree."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_pyflakes_clean():
    p = subprocess.run([sys.executable, "-m", "pyflakes", "swarm", "agents", "fusion", "logs",
                        "tests"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout == "", p.stdout + p.stderr


def test_no_function_over_60_lines_and_no_file_over_400_outside_tests():
    """Small modules with one role each, functions a reader takes in at once."""
    import ast

    over = []
    for pkg in ("swarm", "agents", "fusion", "logs"):
        for f in sorted((ROOT / pkg).rglob("*.py")):
            text = f.read_text()
            if text.count("\n") > 400:
                over.append(f"{f.relative_to(ROOT)}: {text.count(chr(10))} lines")
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    length = node.end_lineno - node.lineno + 1
                    if length > 60:
                        over.append(f"{f.relative_to(ROOT)}:{node.lineno} {node.name}: "
                                    f"{length} lines")
    assert not over, over
