"""A fault kind is one module: outside ``swarm/runtime/faults/kinds/`` no code names a kind
(it asks the registry what a kind declares); the ``FaultHost`` protocol declares everything
the kinds call, and both of its implementations provide it; what the commands' help says of
the kinds is made from the registry. Quick (no processes, no root)."""

import ast
import os
import subprocess
import sys
from pathlib import Path

from helpers import SWARM
from swarm.runtime.faults import kinds as registry

ROOT = Path(__file__).resolve().parents[2]
KINDS_DIR = ROOT / "swarm" / "runtime" / "faults" / "kinds"
PACKAGES = ("swarm", "agents", "fusion", "logs")

# A string equal to a kind's name that is not about the kind, or that reads a recording
# (logs/, swarm/view: the kinds a recording names, older ones included, are its data; those
# layers may not import the registry). Each is (file, string): why.
NOT_THE_KIND = {
    ("fusion/gate.py", "duplicate"): "a reason the gate refuses a sample",
    ("swarm/runtime/faults/inject.py", "duplicate"): "an input inject forges (the gate's)",
    ("fusion/service.py", "late"): "the fusion's event: a sample missed the deadline",
    ("swarm/kernel/events.py", "late"): "that event's declared detail",
    ("logs/foxglove.py", "late"): "that event's kind",
    ("logs/timeline.py", "late"): "that event's mark",
    ("swarm/kernel/stdio.py", "stop"): "a message of the stdio protocol",
    ("swarm/commands/services.py", "inject"): "the swarm inject command",
    ("swarm/runtime/fault_setup.py", "inject"): "the swarm inject command (spawned)",
    ("swarm/runtime/run_summary.py", "loss"): "a key of the run's summary",
    ("swarm/bench/scale.py", "loss"): "a key of the run's summary (whose messages it lost)",
    ("swarm/commands/conform.py", "pause"): "a conformance case named after its schedule",
    **{("logs/fault_traits.py", k): "LEGACY_LANES/LEGACY_TRAITS: how to read recordings "
       "made before fault events carried their kind's lane and traits"
       for k in ("kill", "stop", "pause", "partition", "loss", "bandwidth", "delay", "clock",
                 "crash", "inject")},
}


def builtin_kinds() -> list[str]:
    """The kinds of the package, in rank order (a test module may have loaded toy ones)."""
    return registry.kinds_where(lambda k: KINDS_DIR in Path(sys.modules[type(k).__module__]
                                                             .__file__).parents)


def kind_name_literals() -> set[tuple[str, str, int]]:
    """(file, string, line) of every string constant equal to a built-in kind's name in the
    project's code outside the kinds' package."""
    names = set(builtin_kinds())
    found = set()
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            if KINDS_DIR in f.parents:
                continue
            for node in ast.walk(ast.parse(f.read_text(), str(f))):
                if isinstance(node, ast.Constant) and node.value in names:
                    found.add((str(f.relative_to(ROOT)), node.value, node.lineno))
    return found


def test_no_code_outside_the_kinds_package_names_a_kind():
    found = kind_name_literals()
    named = sorted(f"{f}:{line}: {s!r}" for f, s, line in found if (f, s) not in NOT_THE_KIND)
    assert named == [], ("these name fault kinds outside swarm/runtime/faults/kinds/: declare "
                         "a capability on the kind and ask the registry instead "
                         "(registry.get(kind), kinds_with(capability))\n" + "\n".join(named))
    stale = sorted(set(NOT_THE_KIND) - {(f, s) for f, s, _ in found})
    assert stale == [], f"exempted, but no longer there: {stale}"


def calls_on(name: str, tree) -> set[str]:
    """The attributes read on the variable ``name`` (``host.signal_child`` -> signal_child)."""
    return {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)
            and isinstance(n.value, ast.Name) and n.value.id == name}


def protocol_members() -> set[str]:
    from swarm.runtime.faults.host import FaultHost

    return {m for m in vars(FaultHost) if not m.startswith("_")} | \
        set(FaultHost.__annotations__)


def test_the_fault_host_declares_what_the_kinds_call_and_both_hosts_have_it():
    from swarm.runtime.cluster_faults import ClusterFaultHost
    from swarm.runtime.fault_setup import RunFaultHost

    used = set()
    for f in sorted(KINDS_DIR.glob("*.py")) + [Path(__file__).parent / "toy_kinds.py"]:
        used |= calls_on("host", ast.parse(f.read_text()))
    nemesis = ast.parse((KINDS_DIR.parent / "nemesis.py").read_text())
    used |= calls_on("h", nemesis) | {n.attr for n in ast.walk(nemesis)
                                      if isinstance(n, ast.Attribute)
                                      and isinstance(n.value, ast.Attribute)
                                      and n.value.attr == "host"}
    declared = protocol_members()
    assert used - declared == set(), f"FaultHost does not declare {sorted(used - declared)}"
    for impl in (RunFaultHost, ClusterFaultHost):
        missing = sorted(m for m in declared if not hasattr(impl, m))
        assert missing == [], f"{impl.__name__} lacks {missing}"


def test_the_help_lists_the_registry_s_kinds_plugged_in_ones_too():
    here = Path(__file__).resolve().parent
    env = {**os.environ, "SWARM_FAULT_KINDS": "toy_kinds",
           "PYTHONPATH": os.pathsep.join([str(here), os.environ.get("PYTHONPATH", "")])}
    p = subprocess.run([*SWARM, "run", "--help"], capture_output=True, text=True, timeout=120,
                       env={**env, "COLUMNS": "1000"})
    assert p.returncode == 0, p.stderr
    line = next(x for x in p.stdout.splitlines() if "--faults FILE.toml " in x)
    assert f"{', '.join(builtin_kinds())}, flux, tag (see" in line  # the toy kinds: by rank


def test_the_special_cases_are_declared_by_the_kinds():
    """What used to be lists of names elsewhere, now each kind's declaration (the same sets,
    in the same order: a seed of chaos --hosts draws what it drew)."""
    from swarm.runtime.faults.chaos import host_kinds

    assert host_kinds() == ["crash", "partition", "pause", "kill"]
    assert registry.kinds_with("cluster") == builtin_kinds()  # (a plug-in says so itself)
    assert registry.kinds_where(lambda k: k.on_hosts) == [
        "partition", "loss", "bandwidth", "delay", "crash"]
    assert registry.kinds_with("needs_netem") == ["delay"]
    assert registry.kinds_with("needs_clock_file") == ["clock"]
    assert registry.kinds_with("needs_injector") == ["inject"]
    assert registry.kinds_with("in_fusion") == ["drop", "duplicate", "reorder", "late"]
    assert registry.kinds_with("downs_host") == registry.kinds_with("cluster_only") == ["crash"]


def test_message_faults_reach_the_fusion_as_what_they_do():
    """The fusion is given each message fault as its effect (the kernel knows no kind); the
    effects are those the kinds had when the kernel named them."""
    from swarm.kernel.message_faults import Filter, from_entries
    from swarm.runtime.faults.kinds.message import fusion_entries

    entries = [{"kind": "kill", "target": "uav/1", "step": 2},
               {"kind": "drop", "target": "uav/1", "step": 2, "until_step": 4, "percent": 100},
               {"kind": "duplicate", "target": "uav/2", "step": 2, "until_step": 4},
               {"kind": "late", "target": "uav/*", "step": 5, "until_step": 7, "steps": 2},
               {"kind": "reorder", "target": "fusion", "step": 8, "until_step": 12}]
    given = fusion_entries(entries)
    assert [(e["index"], e["name"]) for e in given] == [
        (2, "drop"), (3, "duplicate"), (4, "late"), (5, "reorder")]
    f = Filter(from_entries(given, uavs=3, end=12), seed=7)
    assert f.deliveries(1, 10, 2) == (0, "drop:2", None)
    assert f.deliveries(2, 10, 3) == (2, "duplicate:3", None)
    assert f.deliveries(3, 10, 3) == (1, None, None)
    assert f.deliveries(3, 11, 5) == (0, "late:4", 7)
    assert [f.deliveries(1, s, s)[2] for s in (8, 9, 10, 11)] == [9, 9, 11, 11]
    assert fusion_entries([{"kind": "no-such", "target": "uav/1", "step": 1}]) == []


def test_a_broken_plugin_still_lets_the_parser_build():
    """The help is made when shown: building the parser loads no kind (so neither a UAV's
    start nor an unrelated command pays for it, or fails on a broken $SWARM_FAULT_KINDS)."""
    code = ("import sys; from swarm.cli import build_parser; build_parser(); "
            "print('swarm.runtime.faults.kinds.kill' in sys.modules)")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=60, env={**os.environ, "SWARM_FAULT_KINDS": "no_such_module"})
    assert p.returncode == 0 and p.stdout.strip() == "False", p.stderr


def test_a_fault_event_says_its_kinds_traits_and_old_recordings_read_as_the_kinds_are():
    """The checker and the viewer read what a fault was from its event (lane, traits); the
    tables for recordings made before events said so agree with the kinds of today."""
    from logs.fault_traits import LEGACY_LANES, LEGACY_TRAITS, lane_of, traits_of
    from swarm.kernel.events import Fault

    for name, traits in LEGACY_TRAITS.items():
        assert set(registry.get(name).traits) == set(traits), name
    for name, lane in LEGACY_LANES.items():
        assert registry.get(name).lane == lane, name
    for name in builtin_kinds():  # what an event of today says wins over the old tables
        kind = registry.get(name)
        said = Fault(index=1, action=name, lane=kind.lane, traits=kind.traits)
        assert traits_of(said) == set(kind.traits) and lane_of(said) == kind.lane
    assert traits_of(Fault(index=1, action="kill")) == {"ends_process"}  # an old recording's
    assert traits_of(Fault(index=1, action="kill", traits=[])) == set()  # said: none
    assert traits_of(None) == set()
