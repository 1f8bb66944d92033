"""A fusion in another language, behind the stdio protocol v1 (``swarm.kernel.stdio``).

``StdioEngine`` stands where the built-in ``FusionEngine`` stands in ``FusionService``: the
service keeps the bus (tokens and membership, the sample gate, deadlines, sequence numbers,
the journal and history, the barrier, resume), and each step hands the program what it
gathered:

    adapter -> {"type":"init","protocol":1,"role":"fusion","run_id":..,"steps":K,
                "scenario":{..},"members":[ids]}
    adapter -> {"type":"rss", ...the bus sample's fields, uav_id and seq included}  (each)
    adapter -> {"type":"close","step":k,"members":[ids]}
    program -> {"type":"estimate","step":k,"estimate":[x,y],"information":[[a,b],[b,c]],
                "fused":[{"uav_id":i,"seq":n},...]}
    program -> {"type":"waypoint","uav_id":i,"step":k+1,"waypoint":[x,y],"heading":h}
               (one per member of the close)
    adapter -> {"type":"stop"}                            (the program exits 0 within 5 s)

The covariance the estimate carries is the inverse of the program's information matrix
(prior included). What it says is checked as it comes: a step it was not asked, a sample it
was not given, a waypoint for a UAV that is not a member: a ``ProtocolViolation``.
"""

from __future__ import annotations

import numpy as np

from fusion.engine import Command
from fusion.estimators.base import initial_covariance
from fusion.planners.base import Limits
from swarm.kernel.messages import FusedRef
from swarm.kernel.stdio import PROTOCOL, ProtocolViolation, StdioProgram, integer, number, point


class StdioEngine:
    def __init__(self, scenario, run_id: str, argv: list[str]):
        self.scenario = scenario
        self.run = run_id
        self.program = StdioProgram(argv, "fusion")
        self.estimator_name = "stdio"  # (its estimates' "estimator"; the program's own name
        self.planner_name = "stdio"  # is in the fusion's start event)
        self.limits = Limits.from_scenario(scenario)
        self.members_of = lambda: []  # set by the service: who is a member now
        self.step = 0
        # step 0, the prior: the search area's centre and covariance (the program's own
        # prior is its business; its first estimate replaces this)
        self._estimate = np.asarray(scenario.area.center_m, float)
        self._information = np.linalg.inv(initial_covariance(scenario.area))
        self._commands: dict[int, Command] = {}
        self.fused_refs: list[FusedRef] = []
        self._started = False

    def _start(self) -> None:
        self.program.send({"type": "init", "protocol": PROTOCOL, "role": "fusion",
                           "run_id": self.run, "steps": self.scenario.run.steps,
                           "scenario": self.scenario.to_dict(), "members": self.members_of()})
        self._started = True

    # -- what FusionService asks of an engine --------------------------------------------
    def update(self, step: int, samples: list) -> None:
        """Hand the program step ``step``'s samples and close the step; read its estimate and
        its waypoints for step ``step + 1``."""
        if not self._started:
            self._start()
        p, members = self.program, self.members_of()
        extra = p.extra_line()
        if extra is not None:
            raise ProtocolViolation("fusion", self.step, "a line nobody asked for", extra)
        given = {}
        for s in sorted(samples, key=lambda s: s.uav_id):
            given[(s.uav_id, s.seq)] = s
            p.send({"type": "rss", "run": self.run, "sender": f"uav/{s.uav_id}", "step": step,
                    "seq": s.seq, "uav_id": s.uav_id, "position": list(s.position),
                    "heading": s.heading, "rss_db": s.rss_db}, step)
        p.send({"type": "close", "step": step, "members": members}, step)
        self._read_estimate(step, given)
        self._read_waypoints(step, set(members))
        self.step = step

    def _read_estimate(self, step: int, given: dict) -> None:
        msg = self.program.receive(step, ("estimate",))
        line = msg["_line"]
        if integer(msg, "step", "fusion", step) != step:
            raise ProtocolViolation("fusion", step, f"an estimate of step {msg['step']} for "
                                    f"the close of step {step}", line)
        est = point(msg, "estimate", "fusion", step)
        info = msg.get("information")
        if not (isinstance(info, list) and len(info) == 2 and
                all(isinstance(r, list) and len(r) == 2 for r in info)):
            raise ProtocolViolation("fusion", step, "'information' must be [[a, b], [b, c]]",
                                    line)
        m = np.array([[number({"v": v}, "v", "fusion", step) for v in row] for row in info])
        if not np.allclose(m, m.T) or np.linalg.eigvalsh((m + m.T) / 2).min() <= 0:
            raise ProtocolViolation("fusion", step, "'information' is not symmetric positive "
                                    "definite", line)
        refs = []
        for f in msg.get("fused", []) if isinstance(msg.get("fused"), list) else [None]:
            if not isinstance(f, dict):
                raise ProtocolViolation("fusion", step, "'fused' must list {uav_id, seq}", line)
            ref = (integer(f, "uav_id", "fusion", step), integer(f, "seq", "fusion", step))
            if ref not in given:
                raise ProtocolViolation("fusion", step, f"fused uav {ref[0]}'s sample {ref[1]}, "
                                        "which it was not given for this step", line)
            refs.append(FusedRef(*ref))
        self._estimate, self._information, self.fused_refs = np.array(est), m, refs

    def _read_waypoints(self, step: int, members: set[int]) -> None:
        self._commands = {}
        for _ in members:
            msg = self.program.receive(step, ("waypoint",))
            j = integer(msg, "uav_id", "fusion", step)
            if j not in members or j in self._commands:
                raise ProtocolViolation("fusion", step, f"a waypoint for uav {j}, not a member "
                                        "or given twice", msg["_line"])
            if integer(msg, "step", "fusion", step) != step + 1:
                raise ProtocolViolation("fusion", step, f"a waypoint for step {msg['step']} "
                                        f"after the close of step {step}", msg["_line"])
            self._commands[j] = Command(point(msg, "waypoint", "fusion", step),
                                        number(msg, "heading", "fusion", step))

    def plan(self, step: int, samples: list) -> dict[int, Command]:
        """What the program said at the close (its waypoints for ``step + 1``)."""
        return dict(self._commands)

    @property
    def estimate(self) -> np.ndarray:
        return self._estimate

    @property
    def information(self) -> np.ndarray:
        return self._information

    @property
    def covariance(self) -> np.ndarray:
        return np.linalg.inv(self._information)

    def nuisance(self) -> dict:
        return {}

    # -- the end ------------------------------------------------------------------------------
    def finish(self, step: int) -> None:
        if not self._started:
            self._start()
        extra = self.program.extra_line()
        if extra is not None:
            self.program.kill()
            raise ProtocolViolation("fusion", step, "a line nobody asked for", extra)
        self.program.stop(step)

    def close(self) -> None:
        self.program.kill()
