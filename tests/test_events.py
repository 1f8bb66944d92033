"""Typed event details (swarm.kernel.events): every kind the project says is declared, a field
not declared is refused where the event is made (a plug-in's own kind passes untyped), and a
recorded detail reads back typed."""

import re
from pathlib import Path

import pytest

from swarm.kernel.events import DETAILS, Fault, Heal, detail_for, detail_of
from swarm.kernel.messages import Event

ROOT = Path(__file__).resolve().parents[1]
SAID = re.compile(r"""\.event\(\s*(?:"([a-z-]+)"|"([a-z-]+)" if \w+ else "([a-z-]+)")""")


def kinds_said() -> set[str]:
    out = set()
    for package in ("agents", "fusion", "swarm"):
        for path in (ROOT / package).rglob("*.py"):
            for m in SAID.finditer(path.read_text()):
                out |= {k for k in m.groups() if k}
    return out


def test_every_kind_said_is_declared():
    said = kinds_said()
    assert {"join", "bye", "fault", "heal", "leader", "restart"} <= said  # (the scan works)
    assert said <= set(DETAILS), f"undeclared event kinds: {sorted(said - set(DETAILS))}"


def test_a_field_not_declared_is_refused_where_it_is_made():
    with pytest.raises(ValueError, match="declares no field uvs"):
        detail_for("late", uvs=[1])
    assert detail_for("tagged", target="uav/1") == {"target": "uav/1"}  # a plug-in's own
    with pytest.raises(Exception):  # (a wrong type too)
        detail_for("leave", uav="two")


def test_defaults_are_left_out_and_the_detail_reads_back_typed():
    d = detail_for("heal", index=3, targets=("uav/1",), action="kill")
    assert d == {"index": 3, "targets": ["uav/1"], "action": "kill"}
    ev = Event(run="r", sender="launcher", step=4, seq=9, kind="heal", text="", detail=d)
    assert detail_of(ev) == Heal(index=3, targets=["uav/1"], action="kill")


def test_a_foreign_or_damaged_detail_reads_as_none_and_more_fields_are_ignored():
    def ev(kind, detail):
        return Event(run="r", sender="launcher", step=1, seq=1, kind=kind, text="",
                     detail=detail)

    assert detail_of(ev("fault", {"index": "one"})) is None
    assert detail_of(ev("heal", {})) is None  # (index is required)
    assert detail_of(ev("landed", {"index": 1})) is None
    assert detail_of(ev("fault", {"index": 1, "from_a_later_version": True})) == Fault(index=1)
