"""Fusion replicas over hosts: a replica on each of two hosts, an etcd member on each of
three, the UAVs on a third host. The leader's host crashed, then the leader's host isolated
(it keeps its own etcd member, one of three: no quorum, so it cannot renew and stops): a
standby on another host leads from its shadow, and the estimates equal ``swarm sim`` bit
for bit, nothing lost, ``swarm check`` exits 0."""

import pytest

from helpers import swarm_json
from hosts.runs import check, events, faulted

pytestmark = pytest.mark.root

ROLES = [["router", "recorder", "etcd", "uav/1", "uav/2", "uav/3"],
         ["router", "fusion", "etcd"], ["router", "fusion", "etcd"]]


@pytest.fixture(scope="module")
def replicas(lab):
    """The session's lab with this module's cluster file (the default one stays)."""
    lab.replicas = lab.write_cluster(ROLES, name="replicas.toml")
    return lab


@pytest.fixture(scope="module")
def sim():
    return swarm_json("sim", "--uavs", "3", "--steps", "10", "--seed", "7", "--trace",
                      "--quiet")


def leaders(ev) -> list[int]:
    """The replicas that led, in order ("fusion-R leads from step K, term T")."""
    return [int(e["text"].split()[0][7:]) for e in ev if e["kind"] == "leader"]


@pytest.mark.parametrize("kind", ["crash", "partition"])
def test_the_leaders_host_lost_a_standby_on_another_host_leads(replicas, tmp_path, sim, kind):
    s = faulted(replicas, tmp_path, f"hr{kind[:4]}", f'[[fault]]\nstep = 4\nkind = "{kind}"\n'
                'target = "fusion/leader"\nfor_s = 6\n', "--steps", "10", "--seed", "7",
                "--trace", "--lease-ttl", "2", "--pace", "0.5",
                cluster=replicas.replicas)
    assert s["trace"] == sim["trace"] and s["lost"] == 0 and s["complete"]
    ev = events(s["mcap"])
    fault = next(e for e in ev if e["kind"] == "fault")
    first = leaders(ev)[0]  # fusion-R runs on lab-(R+1)
    assert fault["detail"]["resolved"] == [f"host/lab-{first + 1}"]
    assert leaders(ev)[1] == 3 - first  # the other replica led next
    p = check(s["mcap"])
    assert p.returncode == 0, p.stdout[-3000:]
    assert "failover(s)" in p.stdout


def test_chaos_over_a_cluster_with_replicas_draws_the_leaders_host():
    """`swarm chaos --hosts` with fusion replicas on several hosts: a crash or isolation may
    name fusion/leader (in seconds, the schedule's last fault); without replicas the same
    seeds draw what they drew before."""
    import tomllib

    from swarm.runtime.faults.chaos import generate_hosts
    from swarm.runtime.faults.schedule import parse, to_toml

    hosts, kinds = ["lab-1", "lab-2", "lab-3"], ["crash", "partition", "pause", "kill"]
    drawn = [generate_hosts(s, hosts=hosts, fusion_host="lab-2", uavs=3, steps=16,
                            kinds=kinds, replicas=True) for s in range(20)]
    leader = [e for d in drawn for e in d if e.get("target") == "fusion/leader"]
    assert leader and all(e["for_s"] > 2.0 and e["kind"] in ("crash", "partition")
                          for e in leader)
    for d in drawn:
        assert d[-1] in leader or not any(e in leader for e in d)  # the last one
        parse(tomllib.loads(to_toml(d)), uavs=3, steps=16, realtime=False,
              hosts=tuple(hosts))
    plain = [generate_hosts(s, hosts=hosts, fusion_host="lab-2", uavs=3, steps=16,
                            kinds=kinds) for s in range(20)]
    assert not any(e.get("target") == "fusion/leader" for d in plain for e in d)
