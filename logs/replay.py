"""``swarm replay FILE``: republish a recording onto Zenoh, payload bytes exactly as recorded.

Timing follows the recorded log times (``--rate X`` scales it, ``--max`` drops it);
``--topics``/``--exclude`` take glob patterns on the key (``*`` any run of characters);
``--start``/``--end`` are offsets in seconds from the first message; ``--run-id`` remaps the
key prefix ``swarm/<old>/`` to ``swarm/<new>/`` (payloads keep their bytes, so the run id
inside them stays the recorded one). Each message goes out with its channel's encoding
(``application/json`` for the bus channels).

Liveliness, the derived ``/viz`` channels and other non-JSON channels are not replayed unless
a ``--topics`` pattern asks for them, and what is left out is said, with its count. A topic
that is not a concrete Zenoh key (a wildcard, a leading '/') cannot be published: skipped and
said when it was not asked for, refused before anything is sent when it was.
"""

from __future__ import annotations

import fnmatch
import time
from collections import Counter
from dataclasses import dataclass, field

from swarm.kernel.errors import UsageError

ENCODINGS = {"json": "application/json", "protobuf": "application/protobuf"}


def concrete_key(topic: str) -> bool:
    """Whether ``topic`` can be published on: a valid Zenoh key with no wildcard."""
    import zenoh

    chunks = topic.split("/")
    if any(c == "" or "*" in c or c.startswith("$") or "?" in c or "#" in c for c in chunks):
        return False
    try:
        zenoh.KeyExpr(topic)
    except zenoh.ZError:
        return False
    return True


@dataclass
class Selection:
    messages: list = field(default_factory=list)
    skipped: Counter = field(default_factory=Counter)  # reason -> messages
    skipped_topics: dict = field(default_factory=dict)  # reason -> set of topics

    def skip(self, reason: str, topic: str) -> None:
        self.skipped[reason] += 1
        self.skipped_topics.setdefault(reason, set()).add(topic)

    def summary(self) -> str:
        """One line per reason: how many messages on which channels were left out."""
        return "; ".join(f"{n} messages {reason} ({', '.join(sorted(self.skipped_topics[reason])[:3])}"
                         f"{', ...' if len(self.skipped_topics[reason]) > 3 else ''})"
                         for reason, n in self.skipped.items())


def select(messages, topics=(), exclude=(), start_s=None, end_s=None) -> Selection:
    """The messages to replay, in log-time order, and what was left out and why.

    Raises ``UsageError`` when a topic asked for by ``topics`` cannot be published."""
    sel = Selection()
    msgs = sorted(messages, key=lambda m: m.log_time)
    if not msgs:
        return sel
    t0 = msgs[0].log_time
    valid: dict[str, bool] = {}
    for m in msgs:
        rel = (m.log_time - t0) / 1e9
        if (start_s is not None and rel < start_s) or (end_s is not None and rel > end_s):
            continue
        if topics:
            if not any(fnmatch.fnmatchcase(m.topic, p) for p in topics):
                continue
        elif "/alive/" in m.topic:
            sel.skip("of liveliness (ask with --topics)", m.topic)
            continue
        elif m.encoding != "json":
            sel.skip(f"of {m.encoding or 'unknown'} encoding (ask with --topics)", m.topic)
            continue
        if any(fnmatch.fnmatchcase(m.topic, p) for p in exclude):
            continue
        if m.topic not in valid:
            valid[m.topic] = concrete_key(m.topic)
        if not valid[m.topic]:
            if topics:
                raise UsageError(f"topic {m.topic!r} is not a concrete Zenoh key: it cannot "
                                 "be replayed (nothing was sent)")
            sel.skip("on topics that are not Zenoh keys", m.topic)
            continue
        sel.messages.append(m)
    return sel


def remap(topic: str, new_run: str | None) -> str:
    if not new_run or not topic.startswith("swarm/"):
        return topic
    parts = topic.split("/", 2)
    return "/".join(["swarm", new_run] + parts[2:]) if len(parts) == 3 else topic


def replay(session, messages, rate: float = 1.0, as_fast: bool = False, loop: bool = False,
           run_id: str | None = None, stop=None, progress=None) -> dict:
    """Publish ``messages`` (already selected); returns counts and the achieved rate."""
    import zenoh

    from swarm.kernel.bus import reliable_publisher

    pubs = {}
    sent = 0
    t_begin = time.perf_counter()
    rounds = 0
    while True:
        rounds += 1
        if not messages:
            break
        t0 = messages[0].log_time
        wall0 = time.perf_counter()
        for m in messages:
            if stop:
                break
            if not as_fast:
                due = wall0 + (m.log_time - t0) / 1e9 / rate
                delay = due - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
            key = remap(m.topic, run_id)
            pub = pubs.get(key)
            if pub is None:
                enc = zenoh.Encoding(ENCODINGS.get(m.encoding, m.encoding or "zenoh/bytes"))
                pub = pubs[key] = reliable_publisher(session, key, encoding=enc)
            pub.put(m.data)
            sent += 1
            if progress and sent % 1000 == 0:
                progress(sent)
        if not loop or stop:
            break
    for p in pubs.values():
        p.undeclare()
    wall = time.perf_counter() - t_begin
    return {"published": sent, "rounds": rounds, "wall_s": wall,
            "messages_per_s": sent / wall if wall > 0 else None}
