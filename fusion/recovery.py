"""How a fusion comes back: its own journal, the UAVs' and the recorder's histories re-fused
step by step into the same state bit for bit, and the tick it publishes again so that the
UAVs go on. A component of ``fusion.service.FusionService``.
"""

from __future__ import annotations

import msgspec

from fusion.engine import Sample
from swarm.kernel.messages import Estimate, FusedRef, RssSample, decode


class Recovery:
    """A fusion's way back, over its ``service`` (a ``FusionService``: its session, keys,
    journal, sequence, intake, engine and publishing): what the journal says each step
    fused, and how many fused samples the last resume could not find (``gaps``)."""

    def __init__(self, service):
        self.svc = service
        self.journal_fused: dict[int, set] = {}  # step -> (uav, seq) fused, from the journal
        self.gaps = 0
        self.seqs: dict[str, int] = {}  # a standby's sender -> the last number its lives used

    def take_journal(self) -> int:
        """A resuming fusion: what its earlier lives published (on this host's disk) is
        answered for as its own, and its sequence goes on after theirs. Returns how many."""
        import json

        svc = self.svc
        earlier = []
        for key, data in svc.journal.entries():
            try:
                msg = json.loads(data)
                seq = int(msg["seq"])
            except (ValueError, KeyError, TypeError):
                continue  # not a message of ours (a torn or foreign line)
            earlier.append((key, data.decode()))
            sender = msg.get("sender", "fusion")
            if sender == "fusion":
                svc.me.seq = max(svc.me.seq, seq)
            else:  # a standby's own word (it goes on after these numbers too)
                self.seqs[sender] = max(self.seqs.get(sender, 0), seq)
            if key == svc.keys.estimate:  # what each step fused ([uav, seq] pairs)
                try:
                    est = decode(data, Estimate)
                except (msgspec.ValidationError, msgspec.DecodeError):
                    continue
                if est.step > 0:
                    self.journal_fused[est.step] = {(f.uav_id, f.seq) for f in est.fused}
        svc.published[:0] = earlier
        return len(earlier)

    def ask(self, key: str, timeout: float) -> list[dict]:
        """The decoded JSON replies to a query (the ones that decode)."""
        import json

        out = []
        for reply in self.svc.session.get(key, timeout=timeout):
            if reply.ok is None:
                continue
            try:
                d = json.loads(reply.ok.payload.to_bytes())
            except ValueError:
                continue
            if isinstance(d, dict):
                out.append(d)
        return out

    def resume(self, timeout: float = 3.0) -> bool:
        """Rebuild the state of a fusion that died, from what the others kept.

        Every UAV keeps its samples and which step fused each (it saw the estimates); the
        recorder keeps every sample and every step's fused list (it is the only one left when
        the UAVs died with the fusion). Fusing the same samples in the same steps again gives
        the same state bit for bit; samples published but never fused (the step in progress)
        become this step's pending ones. Returns False when nobody has anything (nothing was
        fused yet: start afresh).
        """
        svc = self.svc
        histories = self.ask(svc.keys.history("*"), timeout)
        kept = self.ask(svc.keys.recorder_history, timeout)
        samples: dict[tuple[int, int], dict] = {}
        fused: dict[int, set] = {}
        last_seq, garbled = 0, 0
        for h in histories:  # each answer on its own: a garbled one is counted, not half-read
            try:
                last_seq = max(last_seq, take_uav_history(h, samples, fused))
            except (KeyError, TypeError, ValueError, AttributeError):
                garbled += 1
        for r in kept:
            try:
                take_recorder_history(r, samples, fused)
            except (KeyError, TypeError, ValueError, AttributeError):
                garbled += 1
        for k, refs in self.journal_fused.items():  # our own word for what each step fused
            fused[k] = set(refs)
        self.gaps = 0
        if not samples and not fused:
            return False
        k_last = max(fused, default=0)
        gaps = self.refuse(samples, fused, k_last)
        svc.step = k_last
        self.gaps = gaps  # fused samples nobody could give back: a state with holes
        # carry on the sequence: past what the UAVs saw, what the recorder has of us and what
        # our earlier lives journaled
        svc.me.seq = max(svc.me.seq, last_seq, self.recorded_seq())
        pending = svc.intake.early_for(k_last + 1)
        done = set().union(*fused.values()) if fused else set()
        for ref, s in sorted(samples.items()):
            if s["step"] == k_last + 1 and ref not in done:
                svc.intake.handle(("rss", svc.keys.rss(s["uav_id"]), msgspec.json.encode(s),
                                   False, None), pending)
        svc.event("resume", f"fusion resumed at step {k_last} from {len(histories)} UAV "
                            f"histories{' and the recorder' if kept else ''}"
                            + (f"; {gaps} fused samples nowhere to be found" if gaps else "")
                            + (f"; {garbled} garbled answers left out" if garbled else ""),
                  step=k_last, uavs=len(histories), recorder=bool(kept), missing=gaps,
                  garbled=garbled)
        return True

    def refuse(self, samples: dict, fused: dict, k_last: int) -> int:
        """Fuse again, step by step, the samples each step fused; returns how many of them
        nobody could give back."""
        svc = self.svc
        gaps = 0
        for k in range(1, k_last + 1):
            refs = sorted(fused.get(k, ()))
            batch = [samples[r] for r in refs if r in samples]
            gaps += len(refs) - len(batch)
            for s in batch:
                svc.intake.gate.accept(decode_sample(s))
                svc.intake.poses[s["uav_id"]] = {"position": s["position"],
                                                 "heading": s["heading"], "step": k}
            svc.last_batch = [Sample(s["uav_id"], tuple(s["position"]), s["heading"],
                                     s["rss_db"], s["seq"]) for s in batch]
            svc.last_fused = [FusedRef(s["uav_id"], s["seq"]) for s in batch]
            svc.engine.update(k, svc.last_batch)
        return gaps

    def recorded_seq(self) -> int:
        """The highest sequence number of ours a recorder has (0 without a recorder)."""
        import json

        try:
            for reply in self.svc.session.get(self.svc.keys.recorder_status, timeout=1.0):
                if reply.ok is not None:
                    st = json.loads(reply.ok.payload.to_bytes())
                    return int(st.get("max_seq", {}).get("fusion", 0))
        except (ValueError, TypeError, AttributeError):
            pass
        return 0

    def republish_tick(self, stop=None) -> bool:
        """After a resume: publish again what the dead fusion published (or was about to) at
        the end of its last step: the waypoints and the estimate that tick the UAVs. A UAV
        that already got them ignores the copies; one that did not can go on."""
        svc = self.svc
        if svc.step == 0:
            svc.barrier.hold_before(1, stop)
            svc.publish_estimate([])
            return False
        return svc.publish_step(svc.last_batch, svc.last_fused, stop)


def decode_sample(d: dict) -> RssSample:
    return msgspec.convert(d, RssSample)


def take_uav_history(h: dict, samples: dict, fused: dict) -> int:
    """One UAV's history answer into ``samples`` and ``fused``, all or nothing; the last
    fusion sequence number it saw."""
    mine = {(s["uav_id"], s["seq"]): s for s in h.get("samples", [])}
    steps = {int(step): (int(h["uav_id"]), int(seq)) for step, seq in h.get("fused", {}).items()}
    last = int(h.get("last_fusion_seq", 0))
    samples.update(mine)
    for step, ref in steps.items():
        fused.setdefault(step, set()).add(ref)
    return last


def take_recorder_history(r: dict, samples: dict, fused: dict) -> None:
    """The recorder's answer (every sample, every step's fused list), all or nothing."""
    import json

    mine = {}
    for text in r.get("samples", []):
        s = json.loads(text)
        mine[(s["uav_id"], s["seq"])] = s
    steps = {int(step): {(int(a), int(b)) for a, b in refs}
             for step, refs in r.get("fused", {}).items()}
    for ref, s in mine.items():
        samples.setdefault(ref, s)
    for step, refs in steps.items():
        fused.setdefault(step, set()).update(refs)
