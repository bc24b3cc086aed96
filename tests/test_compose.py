"""compose.yaml runs the same pipeline as pipelines/virat-annotations.yaml.

No Docker engine runs here, so the file is validated by a real Compose binary
(the compose-go package ships one; its Python wrapper always exits 0, so the
binary is called directly) and compared node by node with the pipeline file.
"""

import subprocess
from pathlib import Path

import pytest
import yaml

from services.pipeline import apply_sets, load_pipeline, node_argv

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


def test_compose_runs_the_pipeline_nodes_with_the_same_parameters():
    compose = yaml.safe_load((ROOT / "compose.yaml").read_text(encoding="utf-8"))
    pipeline = apply_sets(load_pipeline(ROOT / "pipelines" / "virat-annotations.yaml"), [])
    services = compose["services"]
    assert set(services) == {"router"} | {n.id for n in pipeline.nodes}
    assert services["router"]["image"].startswith("eclipse/zenoh:")
    assert "--no-multicast-scouting" in services["router"]["command"]
    for node in pipeline.nodes:
        command = services[node.id]["command"]
        assert command[:3] == ["python", "-m", node.module], node.id
        assert command[3:5] == ROUTER, node.id
        expected = [_container_path(a) for a in node_argv(node, pipeline.camera)]
        assert command[5:] == expected, node.id


def test_container_paths_exist_in_the_project():
    compose = yaml.safe_load((ROOT / "compose.yaml").read_text(encoding="utf-8"))
    for name, service in compose["services"].items():
        for arg in service.get("command", []):
            if arg.startswith(CONTAINER_ROOT + "/"):
                local = ROOT / arg[len(CONTAINER_ROOT) + 1:]
                assert local.exists() or local.with_name(local.name + ".viratdata.objects.txt") \
                    .exists(), f"{name}: {arg} is not in the project"
