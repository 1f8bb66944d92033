"""docker-compose.yml validates offline and every service runs a valid swarm command."""

import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from swarm.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]


def test_docker_compose_config_is_valid():
    exe = shutil.which("docker-compose")
    assert exe, "docker-compose is missing (bash tests/run installs it)"
    p = subprocess.run([exe, "-f", str(ROOT / "docker-compose.yml"), "config", "-q"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr


def test_compose_services_are_router_recorder_fusion_and_three_uavs():
    exe = shutil.which("docker-compose")
    assert exe, "docker-compose is missing (bash tests/run installs it)"
    p = subprocess.run([exe, "-f", str(ROOT / "docker-compose.yml"), "config"],
                       capture_output=True, text=True, timeout=60, check=True)
    conf = yaml.safe_load(p.stdout)
    services = conf["services"]
    assert services["router"]["image"].startswith("eclipse/zenoh:")
    assert set(services) == {"router", "recorder", "fusion", "uav1", "uav2", "uav3"}
    parser = build_parser()
    for name, svc in services.items():
        if name == "router":
            continue
        args = parser.parse_args(svc["command"])  # exits (SystemExit) on a bad command line
        assert args.connect == ["tcp/router:7447"]
        assert args.run_id == "demo"
    assert [services[f"uav{j}"]["command"][2] for j in (1, 2, 3)] == ["1", "2", "3"]


@pytest.mark.parametrize("path", ["Dockerfile", "docker-compose.yml"])
def test_container_files_exist(path):
    assert (ROOT / path).is_file()
