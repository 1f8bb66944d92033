"""A UAV in another language, behind the stdio protocol v1 (``swarm.kernel.stdio``).

``StdioUav`` is the built-in ``UavAgent`` with its body swapped: the adapter keeps the bus
(tokens, sequence numbers, the journal and history, terms, the lockstep clock) and the
events a UAV owes the run (a loiter when no command came, a clip when the command could not
be flown), and asks the program where it is and what it measures:

    adapter -> {"type":"init","protocol":1,"role":"uav","run_id":..,"steps":K,"scenario":{..},
                "uav_id":J,"position":[x,y],"heading":h,"source":[x,y],"seed":S}
    adapter -> {"type":"waypoint","step":k,"waypoint":[x,y],"heading":h,"term":t}  (k >= 2)
    adapter -> {"type":"tick","step":k}
    program -> {"type":"rss","step":k,"position":[x,y],"heading":h,"rss_db":z}
    adapter -> {"type":"stop"}                            (the program exits 0 within 5 s)
"""

from __future__ import annotations

import math

from agents.kinematics import follow
from agents.agent import UavAgent
from swarm.kernel.messages import RssSample
from swarm.kernel.stdio import PROTOCOL, ProtocolViolation, StdioProgram, integer, number, point


class StdioUav(UavAgent):
    def __init__(self, *args, argv: list[str], **kw):
        super().__init__(*args, **kw)
        self.program = StdioProgram(argv, f"uav {self.id}")
        self.given = None  # the waypoint for the step about to be measured, if any
        self.program.send({"type": "init", "protocol": PROTOCOL, "role": "uav",
                           "run_id": self.run, "steps": self.sc.run.steps,
                           "scenario": self.sc.to_dict(), "uav_id": self.id,
                           "position": list(self.pos), "heading": self.heading,
                           "source": [float(v) for v in self.truth], "seed": self.sc.run.seed})

    def advance_to(self, step: int) -> None:
        """What the built-in UAV would say of the flight to ``step`` (no command: it loiters;
        a command it cannot fly: clipped), and the command handed to the program."""
        u = self.sc.uavs
        cmd = self.command
        self.given = cmd if cmd is not None and cmd.step == step else None
        if self.given is None:
            self.event("loiter", f"uav {self.id}: no command for step {step}, loitering",
                       for_step=step)
        else:
            _, _, problem = follow(self.pos, self.heading, cmd.waypoint, cmd.heading, u.step_m,
                                   math.radians(u.max_turn_deg))
            self.flown_term = cmd.term
            if problem:
                self.event("clip", f"uav {self.id}: command for step {step} clipped: "
                                   f"{problem}", reason=problem, for_step=step)
        self.command = None

    def measure_and_publish(self, step: int) -> None:
        p = self.program
        extra = p.extra_line()
        if extra is not None:
            raise ProtocolViolation(self.program.role, self.step, "a line nobody asked for (a tick "
                                                      "answered twice?)", extra)
        if self.given is not None and self.given.step == step:
            w = self.given
            p.send({"type": "waypoint", "step": step, "waypoint": list(w.waypoint),
                    "heading": w.heading, "term": w.term}, step)
        self.given = None
        p.send({"type": "tick", "step": step}, step)
        reply = p.receive(step, ("rss",))
        if integer(reply, "step", self.program.role, step) != step:
            raise ProtocolViolation(self.program.role, step, f"answered the tick of step {step} with "
                                    f"step {reply['step']}", reply["_line"])
        self.pos = point(reply, "position", self.program.role, step)
        self.heading = number(reply, "heading", self.program.role, step)
        z = number(reply, "rss_db", self.program.role, step)
        self.step = step
        sample = RssSample(run=self.run, sender=self.me.sender, step=step, seq=self.me.next(),
                           t_wall=self.clock.now(), uav_id=self.id, position=self.pos,
                           heading=self.heading, rss_db=z, term=self.flown_term)
        self.samples.append(sample)
        self.publish("rss", sample)

    def finish(self) -> None:
        """The mission is over: the program is told to stop and must exit 0 in time."""
        extra = self.program.extra_line()
        if extra is not None:
            self.program.kill()
            raise ProtocolViolation(self.program.role, self.step, "a line nobody asked for", extra)
        self.program.stop(self.step)

    def close(self) -> None:
        self.program.kill()
