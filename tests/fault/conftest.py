"""The fault report: every fault test records what it injected and what it measured; the
session ends with a table (and logs/fault-report.json)."""

import json
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

REPORT: list[dict] = []
ROOT = Path(__file__).resolve().parents[2]


def delivery(rec) -> dict:
    """Samples the fusion acknowledged (fused) against those in the recording."""
    fused, recorded = set(), set()
    for m in rec.by_topic("/fusion/estimate"):
        try:
            d = json.loads(m.data)
        except ValueError:  # garbage a test injected on the estimate key
            continue
        if isinstance(d, dict) and d.get("sender") == "fusion":
            fused |= {(f["uav_id"], f["seq"]) for f in d.get("fused", [])}
    for m in rec.by_topic("/rss"):
        try:
            d = json.loads(m.data)
            recorded.add((d["uav_id"], d["seq"]))
        except (ValueError, KeyError, TypeError):
            pass
    return {"acknowledged": len(fused), "recorded": len(fused & recorded),
            "lost": len(fused - recorded)}


@pytest.fixture
def fault_report(request):
    """``fault_report(fault=..., injected=..., survived=..., ...)`` adds a row."""

    def add(**row):
        row.setdefault("test", request.node.name)
        REPORT.append(row)

    return add


def pytest_terminal_summary(terminalreporter):
    if not REPORT:
        return
    tr = terminalreporter
    tr.section("fault report")
    cols = ["fault", "injected", "rejected", "survived", "acknowledged", "recorded", "lost",
            "detect_s", "recover_s"]
    tr.write_line(" | ".join(f"{c:>12}" if c != "fault" else f"{c:<26}" for c in cols))
    for row in REPORT:
        cells = []
        for c in cols:
            v = row.get(c, "")
            if c == "fault":
                cells.append(f"{str(v):<26}")
            else:
                cells.append(f"{v:>12.2f}" if isinstance(v, float) else f"{str(v):>12}")
        tr.write_line(" | ".join(cells))
    out = ROOT / "runs" / "fault-report.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps({"time": time.strftime("%Y-%m-%d %H:%M:%S"), "rows": REPORT},
                              indent=1))
    tr.write_line(f"written to {out}")
