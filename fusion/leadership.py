"""Who of several fusion replicas leads, decided in etcd (as Patroni and Kubernetes do).

A replica campaigns by creating the run's leader key only if it is absent (etcd3gw's
``create``: a transaction), attached to a lease of ``ttl`` seconds; the key's creation
revision is the leader's **term**, a number that only grows, carried by every estimate and
waypoint it publishes. A UAV applies orders only from the highest term it has seen (the
fence: Jepsen found locks and leases alone cannot give mutual exclusion). The leader renews
its lease every ``ttl / 4`` from a thread; it may publish only while its last renewal is
younger than ``ttl / 2`` (``valid``), so it stops before the lease can have expired and a
successor been elected, even when it was paused or cut off from etcd and does not know it.

A leader's death need not wait out its lease: a standby that sees the leader's liveliness
token go (a killed process, a crashed host, a leader cut off from the bus) while it still
hears the UAVs ends that term's lease (``depose``) and campaigns at once. A deposed leader
that is alive learns it at its next renewal (etcd says the lease is gone) and publishes
nothing more; whatever it sent before carries the old term, which the UAVs fence off.
"""

from __future__ import annotations

import threading
import time

from swarm.kernel.specs import DEFAULT_LEASE_TTL_S as LEASE_TTL_S


class Leadership:
    def __init__(self, endpoints: str, run_id: str, name: str, ttl: float = LEASE_TTL_S,
                 tls: tuple[str, str, str] | None = None):
        """``endpoints``: the etcd members' client URLs, comma-separated (any one that
        answers will do: a member down is tried past); ``tls``: (CA, certificate, key) for
        https members that ask for a client certificate."""
        import etcd3gw

        self.clients = []
        for url in filter(None, endpoints.split(",")):
            scheme = "https" if url.startswith("https://") else "http"
            host, port = url.rsplit("//", 1)[-1].rsplit(":", 1)
            self.clients.append(etcd3gw.client(host=host, port=int(port), protocol=scheme,
                                               session=_session(tls),
                                               timeout=max(0.5, ttl / 4)))
        self.key = f"/swarm/{run_id}/fusion/leader"
        self.done_key = f"/swarm/{run_id}/fusion/done"  # the mission's last step was led
        self.name = name
        self.ttl = ttl
        self.term = 0
        self.lease = None
        self._renewed = 0.0  # monotonic time of the last renewal that etcd acknowledged
        self._lost = False  # etcd said our lease is gone (revoked by a successor): fenced
        self._stop = threading.Event()
        self._thread = None

    def _each(self, call):
        """``call(client)`` on the members in turn, from the last that answered."""
        last = None
        for _ in range(len(self.clients)):
            try:
                return call(self.clients[0])
            except Exception as exc:  # that member is down or cut off: the next one
                last = exc
                self.clients.append(self.clients.pop(0))
        raise last if last is not None else RuntimeError("no etcd endpoint")

    # -- what a replica asks -----------------------------------------------------------------
    def campaign(self) -> int:
        """Become leader if nobody is: the new term, or 0 (someone leads, or etcd does not
        answer, or has no quorum)."""
        try:
            if self._each(lambda c: c.get(self.key)):
                return 0  # someone leads: one read, not a lease granted and revoked again
            lease = self._each(lambda c: c.lease(ttl=max(1, round(self.ttl))))
            t = time.monotonic()
            if not lease.client.create(self.key, self.name, lease=lease):
                lease.revoke()
                return 0
            meta = lease.client.get(self.key, metadata=True)
        except Exception:  # etcd down or without quorum: no leader from us
            return 0
        if not meta or meta[0][0].decode() != self.name:
            return 0
        self.lease, self._renewed, self._lost = lease, t, False
        self.term = int(meta[0][1]["create_revision"])
        self._stop.clear()
        self._thread = threading.Thread(target=self._keep, daemon=True, name="lease")
        self._thread.start()
        return self.term

    def leader(self) -> tuple[str, int] | None:
        """(name, term) of the leader now, or None (none, or etcd does not answer)."""
        try:
            meta = self._each(lambda c: c.get(self.key, metadata=True))
        except Exception:
            return None
        if not meta:
            return None
        return meta[0][0].decode(), int(meta[0][1]["create_revision"])

    def depose(self, term: int) -> bool:
        """End the lease of the leader of ``term`` now (its process is gone from the bus: a
        standby saw its liveliness token go), instead of waiting out its TTL: its key goes
        with the lease, and the next campaign can win at once. Only that term's lease: a
        leader elected meanwhile is left alone. True when a lease was ended."""
        import etcd3gw.lease

        try:
            meta = self._each(lambda c: c.get(self.key, metadata=True))
            if not meta or int(meta[0][1]["create_revision"]) != term or \
                    meta[0][0].decode() == self.name:
                return False
            lease_id = int(meta[0][1].get("lease", 0))
            if not lease_id:
                return False
            return self._each(lambda c: etcd3gw.lease.Lease(lease_id, c).revoke())
        except Exception:  # etcd down or without quorum: the TTL ends it
            return False

    def confirm(self) -> bool:
        """Whether etcd says we still lead (our term's key is there): asked when the leader
        has cause to doubt (a step's members went silent: it may be the one cut off, and a
        standby may have deposed it). False when etcd does not answer."""
        try:
            meta = self._each(lambda c: c.get(self.key, metadata=True))
        except Exception:
            return False
        return bool(meta) and int(meta[0][1]["create_revision"]) == self.term

    def mark_done(self, step: int) -> None:
        """Say in etcd that the mission is over (no lease: it outlives us), so that no
        standby that missed the final estimate leads after it. Best effort."""
        try:
            self._each(lambda c: c.put(self.done_key, f"{self.name} {step}"))
        except Exception:
            pass

    def done(self) -> bool:
        """Whether a leader said the mission is over (False when etcd does not answer:
        then nobody can be elected either)."""
        try:
            return bool(self._each(lambda c: c.get(self.done_key)))
        except Exception:
            return False

    def valid(self) -> bool:
        """Whether a leader may still publish: renewed within half the lease."""
        return self.term > 0 and not self._lost and \
            time.monotonic() - self._renewed < self.ttl / 2

    def resign(self) -> None:
        self._stop.set()
        lease, self.lease, self.term = self.lease, None, 0
        if lease is not None:
            try:
                lease.revoke()
            except Exception:
                pass

    # -- the lease --------------------------------------------------------------------------
    def _keep(self) -> None:
        while not self._stop.wait(self.ttl / 4):
            lease = self.lease
            if lease is None:
                return
            t = time.monotonic()
            try:
                ttl = self._each(lambda c: self._refresh(lease, c))
            except Exception:
                continue  # not renewed (no member answers, or no quorum): valid() runs out
            if ttl > 0:
                self._renewed = t
            else:  # etcd answered: the lease is gone (a successor deposed us)
                self._lost = True

    @staticmethod
    def _refresh(lease, client) -> int:
        lease.client = client  # the same lease id, through whichever member answers
        return lease.refresh()


def _session(tls):
    """The HTTP session of one etcd client: ``tls`` (CA, certificate, key) verified and shown
    whatever the environment says (requests lets REQUESTS_CA_BUNDLE, set on many machines,
    override a session's own CA; and a proxy variable must not route loopback or a lab's
    addresses)."""
    import requests

    s = requests.Session()
    s.trust_env = False
    if tls:
        ca, cert, key = tls
        s.verify, s.cert = ca, (cert, key)
    return s
