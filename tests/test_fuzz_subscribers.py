"""Every subscriber's input handler takes arbitrary bytes without raising anything unexpected."""

import json

import msgspec
from hypothesis import given, settings, strategies as st

from agents.uav import UavAgent
from fusion.gate import Rejected, SampleGate
from logs.foxglove import SceneDeriver
from swarm.kernel.messages import RssSample, encode
from swarm.kernel.scenario import Scenario

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats(allow_nan=True)
    | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=10), inner,
                                                                max_size=6),
    max_leaves=20)

fields = st.fixed_dictionaries({}, optional={
    "run": st.sampled_from(["r", "x"]) | st.integers(), "sender": st.sampled_from(["uav/1", "uav/2", "x"]),
    "step": st.integers(-3, 10) | st.floats(), "seq": st.integers(-5, 2**64),
    "uav_id": st.integers(-1, 3) | st.text(max_size=2), "position": st.lists(st.floats(), max_size=3),
    "heading": st.floats(), "rss_db": st.floats() | st.text(max_size=3), "t_wall": st.floats(),
    "extra": json_values})

payloads = (st.binary(max_size=300) | json_values.map(lambda v: json.dumps(v).encode())
            | fields.map(lambda d: json.dumps(d).encode()))


def _valid(step=1, seq=1, **kw):
    d = dict(run="r", sender="uav/1", step=step, seq=seq, uav_id=1, position=(0.0, 0.0),
             heading=0.0, rss_db=-60.0)
    d.update(kw)
    return encode(RssSample(**d))


@settings(max_examples=400, deadline=None)
@given(payload=payloads, key=st.sampled_from(["swarm/r/uav/1/rss", "swarm/r/uav/2/rss",
                                              "swarm/r/uav/x/rss", "swarm/r"]))
def test_fusion_gate_accepts_only_valid_samples(payload, key):
    gate = SampleGate("r", 416.67)
    gate.accept(msgspec.json.decode(_valid(step=1, seq=1), type=RssSample))
    try:
        s = gate.check(key, payload, 2, {1, 2})
    except Rejected as exc:
        assert exc.kind in gate.counts
        return
    assert s.uav_id == 1 and s.sender == "uav/1" and key == "swarm/r/uav/1/rss"
    assert s.seq > 1 and s.step in (2, 3)


@settings(max_examples=300, deadline=None)
@given(payload=payloads)
def test_uav_handlers_survive_anything(payload):
    sent = []
    agent = UavAgent(Scenario(), "r", 1, lambda kind, msg: sent.append((kind, msg)))
    agent.on_waypoint(payload)
    tick = agent.on_tick(payload)
    assert tick is None or (tick.sender == "fusion" and tick.uav_id == 1)
    assert agent.command is None or agent.command.sender == "fusion"


@settings(max_examples=300, deadline=None)
@given(payload=payloads, topic=st.sampled_from(["swarm/r/uav/1/rss", "swarm/r/fusion/estimate",
                                                "swarm/r/truth", "swarm/r/event", "other"]))
def test_foxglove_deriver_survives_anything(payload, topic):
    d = SceneDeriver()
    d.derive("swarm/r/uav/1/rss", _valid(), 1)
    out = d.derive(topic, payload, 10**9)
    assert isinstance(out, list)


def test_gate_duplicate_and_jump_do_not_poison_state():
    gate = SampleGate("r", 416.67)
    first = gate.check("swarm/r/uav/1/rss", _valid(step=1, seq=5), 1, {1})
    gate.accept(first)
    for bad in (_valid(step=2, seq=9, position=(5000.0, 0.0)), _valid(step=2, seq=5)):
        try:
            gate.check("swarm/r/uav/1/rss", bad, 2, {1})
            raise AssertionError("accepted")
        except Rejected:
            pass
    ok = gate.check("swarm/r/uav/1/rss", _valid(step=2, seq=6, position=(400.0, 0.0)), 2, {1})
    assert ok.seq == 6
