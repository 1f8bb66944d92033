"""A UAV for the stdio protocol v1, in plain Python (json and math only), with planted bugs
for the tests: ``STDIO_UAV_BUG`` = ``ignore-waypoints`` (loiters whatever it is told),
``bias`` (+10 dB on every sample), ``twice`` (answers a tick twice), ``far`` (flies two steps
a period), ``hello`` (prints a line that is not a message), or unset: honest."""

import json
import math
import os
import random
import sys

BUG = os.environ.get("STDIO_UAV_BUG", "")


def send(message: dict) -> None:
    sys.stdout.write(json.dumps(message) + "\n")
    sys.stdout.flush()


def main() -> int:
    wp = None
    for line in sys.stdin:
        m = json.loads(line)
        if m["type"] == "init":
            sc, pos, head = m["scenario"], m["position"], m["heading"]
            u = sc["uavs"]
            step_m = u["speed_mps"] * u["period_s"] * (2 if BUG == "far" else 1)
            turn = math.radians(u["max_turn_deg"])
            ch = {**sc["channel"], **sc.get("truth", {})}
            src, rng = m["source"], random.Random(m["seed"] * 1000 + m["uav_id"])
        elif m["type"] == "waypoint":
            wp = m
        elif m["type"] == "tick":
            k = m["step"]
            if k > 1 and wp is not None and wp["step"] == k and BUG != "ignore-waypoints":
                head = wp["heading"]
                pos = [pos[0] + step_m * math.cos(head), pos[1] + step_m * math.sin(head)]
            elif k > 1:  # no command: loiter
                head += turn
                pos = [pos[0] + step_m * math.cos(head), pos[1] + step_m * math.sin(head)]
            d = max(math.dist(pos, src), ch["d0_m"])
            z = (ch["pt_dbm"] - ch["pl0_db"] - 10 * ch["path_loss_exponent"] *
                 math.log10(d / ch["d0_m"]) + rng.gauss(0, ch["sigma_db"]))
            if BUG == "bias":
                z += 10.0
            if BUG == "hello" and k == 3:
                print("hello", flush=True)
            reply = {"type": "rss", "step": k, "position": pos, "heading": head, "rss_db": z}
            send(reply)
            if BUG == "twice" and k == 3:
                send(reply)
        elif m["type"] == "stop":
            return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
