"""``swarm run``: router, recorder, UAVs and fusion as separate OS processes on this machine.

Start order (each waits for the previous one's liveliness token): router, recorder (so the
recording has everything), the UAVs, then the fusion (told how many UAVs to expect, so that
step 1 fuses all of them and lockstep equals ``swarm sim``). Children are spawned (fresh
interpreters, each opening its own Zenoh session), run in their own process group, and get
SIGTERM if the launcher dies. On the way out, normal or not, the launcher stops UAVs and fusion,
waits for the recorder to have every sender's last message, stops the recorder (which finishes
a valid MCAP file) and the router, and kills whatever is left.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from swarm.kernel.errors import SwarmError
from swarm.kernel.interpreter import swarm_command

PARENT_ENV = "SWARM_PARENT_PID"  # set for the children of a launcher


@dataclass
class Child:
    name: str
    argv: list[str]
    proc: subprocess.Popen | None = None
    expected_exit: bool = False
    host: str | None = None  # a remote child: the host it runs on (its proc is the ssh)

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def signal(self, sig) -> None:
        """``sig`` to the child's process group: here with killpg; on a host, as a line to
        its keeper over the ssh session (``swarm.runtime.keeper``)."""
        if self.host is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass
            return
        try:
            self.proc.stdin.write(f"{signal.Signals(sig).name[3:]}\n".encode())
            self.proc.stdin.flush()
        except (OSError, ValueError):  # the session is gone: so is the service
            pass

    def hang_up(self) -> None:
        """A remote child: close its session's input (its keeper stops the service); then
        the ssh ends by itself once the service has."""
        if self.host is not None and self.proc.stdin is not None:
            try:
                self.proc.stdin.close()
            except OSError:
                pass


@dataclass
class Launcher:
    run_id: str
    scenario_path: Path
    log_path: Path
    connect: list[str]
    zenoh_config: str | None
    children: list[Child] = field(default_factory=list)

    def _zenoh_args(self) -> list[str]:
        args = []
        for c in self.connect:
            args += ["--connect", c]
        if self.zenoh_config:
            args += ["--zenoh-config", self.zenoh_config]
        return args

    configs: dict[str, str] | None = None  # --secure: one Zenoh config file per process
    zygote: object | None = None  # a swarm.runtime.forked.Zygote once started

    def start_zygote(self) -> None:
        """The process UAVs are forked from (``swarm.commands.zygote``), a child like others."""
        from swarm.runtime.forked import Zygote

        env = dict(os.environ, **{PARENT_ENV: str(os.getpid())})
        self.zygote = Zygote.start(self.run_id, env, self.log_path)
        self.children.append(Child("zygote", list(self.zygote.proc.args), self.zygote.proc))

    def spawn(self, name: str, *args: str, zenoh_args: bool = True, wrap=None, connect=None,
              env=None, remote=None, pidfile: str | None = None,
              cwd: str | None = None, fork: bool = False,
              program: list[str] | None = None) -> Child:
        """Start ``swarm <args>`` as child ``name``: in its own process group, dying with us.

        ``wrap``: an argv prefix (``ip netns exec NS``: the child in a network namespace,
        where ``connect`` gives the endpoints it reaches the router at); ``env``: extra
        environment variables. ``remote`` (a ``swarm.runtime.remote.Remote``): the child runs
        on that host under ``swarm keep`` (``pidfile`` there), over one ssh session that it
        dies with; its output comes back into the run's log, each line prefixed with the
        host's name; ``cwd``: the directory it runs in there. ``fork``: forked from the
        zygote (when one runs and the child needs no wrapper) instead of a new interpreter.
        ``program``: not ``swarm`` but this command line (a node that joins the bus itself:
        its spec in its environment says how)."""
        if program is not None:
            return self._spawn_program(name, program, wrap, env, remote, pidfile, cwd)
        tail = list(args)
        config = self.config_of(name)
        if config is not None:
            tail += ["--zenoh-config", config]
        elif connect is not None:
            tail += [a for ep in connect for a in ("--connect", ep)]
        elif zenoh_args:
            tail += self._zenoh_args()
        if remote is not None:
            return self._spawn_remote(name, tail, remote, env or {},
                                      [*(["--pidfile", pidfile] if pidfile else []),
                                       *(["--cwd", cwd] if cwd else [])])
        argv = [*(wrap or []), *swarm_command(), *tail]
        child = Child(name, argv)
        env = dict(os.environ, **{PARENT_ENV: str(os.getpid())}, **(env or {}))
        if fork and self.zygote is not None and not wrap:
            child.proc = self.zygote.fork(name, tail, env, self.log_path)
            self.children.append(child)
            return child
        log = open(self.log_path, "ab")
        child.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                                      env=env, start_new_session=True)
        log.close()
        self.children.append(child)
        return child

    def config_of(self, name: str) -> str | None:
        """--secure: child ``name``'s own Zenoh configuration (its certificate); None when
        the run has none, or the child holds no session (an etcd member). A child of a
        secure run without one is refused: it would join the bus without a certificate."""
        if self.configs is None or name.startswith("etcd-"):
            return None
        identity = "injector" if name.startswith("injector-") else name
        if identity not in self.configs:
            raise SwarmError(f"--secure: no certificate was made for {name}")
        return self.configs[identity]

    def _spawn_program(self, name, program, wrap, env, remote, pidfile, cwd) -> Child:
        if remote is not None:
            return self._spawn_remote(name, list(program), remote, env or {},
                                      [*(["--pidfile", pidfile] if pidfile else []),
                                       *(["--cwd", cwd] if cwd else []), "--program"])
        argv = [*(wrap or []), *program]
        child = Child(name, argv)
        log = open(self.log_path, "ab")
        child.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                                      env=dict(os.environ, **{PARENT_ENV: str(os.getpid())},
                                               **(env or {})),
                                      start_new_session=True)
        log.close()
        self.children.append(child)
        return child

    def _spawn_remote(self, name, tail, remote, env, keep_args) -> Child:
        import threading

        command = [*(["env", *[f"{k}={v}" for k, v in env.items()]] if env else []),
                   *remote.swarm_argv("keep", *keep_args, "--", *tail)]
        argv = remote.argv(command)
        child = Child(name, argv, host=remote.name)
        child.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, start_new_session=True)
        prefix = f"[{remote.name}] ".encode()

        def relay(stream=child.proc.stdout) -> None:
            with open(self.log_path, "ab", buffering=0) as log:
                for line in stream:
                    log.write(prefix + line)

        threading.Thread(target=relay, daemon=True, name=f"log {name}").start()
        self.children.append(child)
        return child

    def find_last(self, name: str) -> Child | None:
        found = [c for c in self.children if c.name == name]
        return found[-1] if found else None

    def died(self) -> list[Child]:
        """Children that exited when nobody asked them to."""
        return [c for c in self.children if c.proc.poll() is not None and not c.expected_exit]

    def stop(self, child: Child, sig=signal.SIGTERM, timeout: float = 5.0) -> None:
        child.expected_exit = True
        if child.alive:
            child.signal(sig)
            try:
                child.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.kill(child)

    @staticmethod
    def kill(child: Child) -> None:
        child.signal(signal.SIGKILL)
        child.hang_up()
        try:
            child.proc.wait(5)
        except subprocess.TimeoutExpired:
            pass
        if child.host is not None and child.proc.poll() is None:
            try:  # the ssh session itself (its keeper stops the service when it ends)
                os.killpg(child.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            child.proc.wait(5)

    def shutdown(self) -> None:
        """Stop everyone; recorder and router last. Leaves no process behind (a paused child
        is continued first: a stopped process never acts on SIGTERM)."""
        for c in self.children:
            if c.alive:
                c.signal(signal.SIGCONT)
        recorders = [c for c in self.children if c.name == "recorder"]
        routers = [c for c in self.children if is_router(c.name)]
        zygotes = [c for c in self.children if c.name == "zygote"]  # after what it forked:
        order = [c for c in self.children  # it reports their exit codes
                 if c not in recorders and c not in routers and c not in zygotes]
        for c in order:
            c.expected_exit = True
            if c.alive:
                c.signal(signal.SIGTERM)
        for c in order:
            self.stop(c)
        if self.zygote is not None:
            self.zygote.close()
        for c in zygotes:
            self.stop(c, timeout=15.0)
        for c in recorders + routers:
            self.stop(c, signal.SIGINT, timeout=10.0)
        for c in self.children:
            if c.proc.poll() is None:
                self.kill(c)


def is_router(name: str) -> bool:
    """``router``, or a cluster's ``router@HOST``."""
    return name == "router" or name.startswith("router@")


def serves_to_the_end(name: str) -> bool:
    """A child that runs until the launcher stops it (routers, the recorder, the viewer,
    the zygote, etcd members), not one that finishes by itself when the mission is over."""
    return name in ("recorder", "viewer", "zygote") or is_router(name) or \
        name.startswith("etcd-")


def wait_port(host: str, port: int, timeout: float, child: Child | None = None) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if child is not None and not child.alive:
            raise SwarmError(f"{child.name} exited with {child.proc.returncode} before listening")
        with socket.socket() as s:
            s.settimeout(0.2)
            try:
                s.connect((host, port))
                return
            except OSError:
                time.sleep(0.05)
    raise SwarmError(f"nothing listens on {host}:{port} after {timeout:.0f} s")


def new_run_id() -> str:
    return time.strftime("run-%Y%m%d-%H%M%S-", time.localtime()) + os.urandom(2).hex()


def die_with_parent() -> None:
    """In a child: get SIGTERM when the parent dies, so no process outlives its launcher."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() == 1:  # the parent already died before prctl
            os._exit(1)
    except OSError:
        pass


def as_child() -> None:
    """In a service started by a launcher: die with it (SIGTERM via PR_SET_PDEATHSIG), and
    exit at once if it is already gone."""
    parent = os.environ.get(PARENT_ENV)
    if parent:
        die_with_parent()
        if str(os.getppid()) != parent:
            os._exit(1)
