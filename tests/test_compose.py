"""compose.yaml runs the same pipeline as the file its `x-pipeline` names
(pipelines/virat-synthetic.yaml, the pixel pipeline).

No Docker engine runs here, so the file is validated by a real Compose binary
(the compose-go package ships one; its Python wrapper always exits 0, so the
binary is called directly) and compared node by node with the pipeline file.
"""

import importlib.util
import subprocess
from pathlib import Path

import pytest
import yaml

from stare.services.pipeline import apply_sets, load_pipeline, node_argv

ROOT = Path(__file__).resolve().parents[1]
CONTAINER_ROOT = "/app"
ROUTER = ["--connect", "tcp/router:7447"]


def _compose_binary() -> Path:
    compose = pytest.importorskip("compose", reason="compose-go is a test dependency")
    binary = Path(compose.__file__).parent / "docker-compose"
    if not binary.exists():
        pytest.skip(f"compose-go installed without its binary ({binary})")
    return binary


def test_compose_file_is_valid_for_a_real_compose_binary():
    result = subprocess.run([str(_compose_binary()), "-f", "compose.yaml", "config", "--quiet"],
                            cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr


def _container_path(arg: str) -> str:
    return arg.replace(str(ROOT), CONTAINER_ROOT)


def _pipeline_services(compose: dict) -> dict:
    """The services that mirror pipeline nodes: all but the router and the optional
    observers (services with ``profiles``, started only on request)."""
    return {name: s for name, s in compose["services"].items()
            if name != "router" and not s.get("profiles")}


def test_compose_runs_the_pipeline_nodes_with_the_same_parameters():
    compose = yaml.safe_load((ROOT / "compose.yaml").read_text(encoding="utf-8"))
    pipeline = apply_sets(load_pipeline(ROOT / compose["x-pipeline"]), [])
    services = compose["services"]
    observers = {n for n, s in compose["services"].items() if s.get("profiles")}
    # the pipeline's optional nodes (its viewer) are optional services in compose
    nodes = [n for n in pipeline.nodes if n.id not in observers]
    assert set(_pipeline_services(compose)) == {n.id for n in nodes}
    assert services["router"]["image"].startswith("eclipse/zenoh:")
    assert "--no-multicast-scouting" in services["router"]["command"]
    for node in nodes:
        command = services[node.id]["command"]
        assert command[:3] == ["python", "-m", node.module], node.id
        assert command[3:5] == ROUTER, node.id
        expected = [_container_path(a) for a in node_argv(node, pipeline.camera)]
        assert command[5:] == expected, node.id


def test_container_paths_exist_in_the_project():
    compose = yaml.safe_load((ROOT / "compose.yaml").read_text(encoding="utf-8"))
    for name, service in compose["services"].items():
        for arg in service.get("command", []):
            if arg.startswith(CONTAINER_ROOT + "/out/"):  # an output, on the ./out mount
                assert "./out:/app/out" in service.get("volumes", []), name
            elif arg.startswith(CONTAINER_ROOT + "/"):
                local = ROOT / arg[len(CONTAINER_ROOT) + 1:]
                assert local.exists() or local.with_name(local.name + ".viratdata.objects.txt") \
                    .exists(), f"{name}: {arg} is not in the project"


def _normalised() -> dict:
    """compose.yaml as the real Compose binary resolves it (long syntax everywhere),
    optional services included."""
    import json

    result = subprocess.run([str(_compose_binary()), "-f", "compose.yaml", "--profile", "*",
                             "config", "--format", "json"], cwd=ROOT, capture_output=True,
                            text=True, timeout=60)  # every profile: the viewer too
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)["services"]


def test_the_router_only_uses_explicit_endpoints_and_is_not_published():
    router = _normalised()["router"]
    command = router["command"]
    assert command[command.index("--listen") + 1].startswith("tcp/")
    assert "--no-multicast-scouting" in command
    assert "--cfg=scouting/gossip/enabled:false" in command
    assert not router.get("ports"), "the router is for the compose network only"


def test_published_ports_bind_localhost_only():
    services = _normalised()
    assert services["viewer"]["ports"], "the viewer publishes its ports"
    for name, service in services.items():
        for port in service.get("ports") or []:
            assert port.get("host_ip") == "127.0.0.1", (name, port)


def _uses_shared_memory(module: str) -> bool:
    source = Path(importlib.util.find_spec(module).origin).read_text(encoding="utf-8")
    return "shm" in source


def test_shared_memory_services_share_ipc_and_have_shm_size():
    """A service using Zenoh shared memory shares the IPC namespace (and /dev/shm) of a
    ``shareable`` owner with enough ``shm_size`` (Docker sizes /dev/shm on the owner)."""
    assert _uses_shared_memory("stare.services.ingest")
    assert not _uses_shared_memory("stare.services.parser")
    services = _normalised()
    for name, service in services.items():
        command = service.get("command") or []
        if command[:2] != ["python", "-m"] or not _uses_shared_memory(command[2]):
            continue
        ipc = service.get("ipc", "")
        owner = ipc.removeprefix("service:") if ipc.startswith("service:") else name
        assert services[owner].get("ipc") == "shareable", (name, ipc)
        assert int(services[owner].get("shm_size", 0)) >= 64 * 2**20, (name, owner)


def test_container_data_paths_are_mounted():
    # Recordings and models are not in the image (see the Dockerfile): volumes.
    for name, service in _normalised().items():
        mounts = [v["target"] for v in service.get("volumes") or []]
        for arg in service.get("command") or []:
            if arg.startswith((CONTAINER_ROOT + "/recordings", CONTAINER_ROOT + "/models")):
                assert any(arg.startswith(m + "/") for m in mounts), (name, arg)


def test_optional_observers_are_services_on_the_same_router():
    from stare.services.pipeline import SERVICES

    compose = yaml.safe_load((ROOT / "compose.yaml").read_text(encoding="utf-8"))
    observers = {n: s for n, s in compose["services"].items() if s.get("profiles")}
    assert "viewer" in observers
    modules = {module for module, _ in SERVICES.values()}
    for name, service in observers.items():
        command = service["command"]
        assert command[:2] == ["python", "-m"] and command[2] in modules, name
        assert command[3:5] == ROUTER, name
    viewer = observers["viewer"]["command"]
    ports = observers["viewer"]["ports"]
    for flag in ("--web-port", "--grpc-port"):
        port = viewer[viewer.index(flag) + 1]
        assert f"127.0.0.1:{port}:{port}" in ports, flag
