"""``swarm replay FILE``: republish a recording onto Zenoh, payload bytes exactly as recorded.

Timing follows the recorded log times (``--rate X`` scales it, ``--max`` drops it);
``--topics``/``--exclude`` take glob patterns on the key (``*`` any run of characters);
``--start``/``--end`` are offsets in seconds from the first message; ``--run-id`` remaps the
key prefix ``swarm/<old>/`` to ``swarm/<new>/`` (payloads keep their bytes, so the run id
inside them stays the recorded one). Liveliness and derived ``/viz`` channels are not
replayed unless a ``--topics`` pattern asks for them.
"""

from __future__ import annotations

import fnmatch
import time



def select(messages, topics=(), exclude=(), start_s=None, end_s=None):
    """The messages to replay, in log-time order."""
    msgs = sorted(messages, key=lambda m: m.log_time)
    if not msgs:
        return []
    t0 = msgs[0].log_time
    out = []
    for m in msgs:
        rel = (m.log_time - t0) / 1e9
        if start_s is not None and rel < start_s:
            continue
        if end_s is not None and rel > end_s:
            continue
        if topics:
            if not any(fnmatch.fnmatchcase(m.topic, p) for p in topics):
                continue
        elif "/alive/" in m.topic or m.topic.startswith("/viz") or m.encoding != "json":
            continue
        if any(fnmatch.fnmatchcase(m.topic, p) for p in exclude):
            continue
        out.append(m)
    return out


def remap(topic: str, new_run: str | None) -> str:
    if not new_run or not topic.startswith("swarm/"):
        return topic
    parts = topic.split("/", 2)
    return "/".join(["swarm", new_run] + parts[2:]) if len(parts) == 3 else topic


def replay(session, messages, rate: float = 1.0, as_fast: bool = False, loop: bool = False,
           run_id: str | None = None, stop=None, progress=None) -> dict:
    """Publish ``messages`` (already selected); returns counts and the achieved rate."""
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
                pub = pubs[key] = reliable_publisher(session, key)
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
