"""The check of a cluster's hosts before a run: one command per host within one deadline,
and a host that does not answer named with the step it hung in (real processes that hang,
no ssh needed: a host whose destination is ``local`` runs the same script here)."""

import os
import time

import pytest

from swarm import __version__
from swarm.kernel.errors import UsageError
from swarm.kernel.interpreter import swarm_command
from swarm.runtime import preflight
from swarm.runtime.remote import Local


class SlowShell(Local):
    """A host whose shell takes a minute to start (a ~/.bashrc stuck on pyenv's lock)."""

    def shell_argv(self, script: str) -> list[str]:
        return ["sh", "-c", "sleep 60; " + script]


def check(remote, tmp_path, timeout=30.0, overwrite=False):
    return preflight.check_host(remote, " ".join(remote.swarm), f"swarm {__version__}",
                                str(tmp_path / "work" / "run1" / "a"), str(tmp_path / "work"),
                                overwrite, etcd=False, netem_probe=None, timeout=timeout)


def test_a_host_that_answers_is_claimed_with_its_owner(tmp_path):
    found = check(Local("a", swarm=tuple(swarm_command())), tmp_path)
    assert found.version == f"swarm {__version__}" and found.stale == []
    owner = (tmp_path / "work" / "run1" / "a" / "owner").read_text().split()
    assert owner[1] == str(os.getpid()) and preflight.owner_dead(" ".join(owner)) is False
    with pytest.raises(UsageError, match="run id 'run1' is in use there"):
        check(Local("a", swarm=tuple(swarm_command())), tmp_path)


def test_a_shell_stuck_in_its_startup_files_is_named_within_the_deadline(tmp_path):
    t = time.monotonic()
    with pytest.raises(UsageError) as e:
        check(SlowShell("a", swarm=tuple(swarm_command())), tmp_path, timeout=2.0)
    assert time.monotonic() - t < 10
    assert "host a: no answer after 2 s while starting its shell" in str(e.value)
    assert "start-up files" in str(e.value) and "\n" not in str(e.value)


def test_a_swarm_command_that_hangs_is_named(tmp_path):
    with pytest.raises(UsageError) as e:
        check(Local("a", swarm=("sh", "-c", "sleep 60", "hung")), tmp_path,
              timeout=2.0)
    assert "while running `sh -c sleep 60 hung --version`" in str(e.value), str(e.value)
    assert not (tmp_path / "work" / "run1").exists()  # nothing claimed


def test_a_missing_command_and_another_version_are_refused(tmp_path):
    with pytest.raises(UsageError, match="has no no-such-swarm command"):
        check(Local("a", swarm=("no-such-swarm",)), tmp_path)
    with pytest.raises(UsageError, match="runs 'v0 --version', this is swarm"):
        check(Local("a", swarm=("echo", "v0")), tmp_path)


def test_a_dead_controllers_directory_is_found_a_live_ones_is_not(tmp_path):
    import subprocess

    dead = subprocess.Popen(["true"])
    dead.wait()
    for run, pid in (("old", dead.pid), ("live", os.getpid())):
        d = tmp_path / "work" / run / "a"
        d.mkdir(parents=True)
        (d / "owner").write_text(f"{preflight.boot_id()} {pid} "
                                 f"{preflight.start_time(os.getpid())}\n")
    found = check(Local("a", swarm=tuple(swarm_command())), tmp_path)
    assert found.stale == [str(tmp_path / "work" / "old" / "a")]
