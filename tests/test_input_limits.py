"""Inputs sized to exhaust memory or the stack: YAML files and model files are refused
with an error naming the file and the limit, before anything big is built."""

from __future__ import annotations

import io
import shutil
import tracemalloc
import zipfile

import numpy as np
import pytest
from zenoh_fixtures import ROOT

from stare.cli.main import main
from stare.services.pipeline import PipelineError, load_pipeline
from stare.services.runtime import safe_yaml
from stare.services.runtime.config import ConfigError, ServiceConfig, load_config
from stare.services.runtime.security import SecurityError, load_security_file
from stare.vision.detectors import ModelError, load_detector
from stare.vision.model_files import MAX_ARRAY_BYTES
from stare.vision.tracking.persons import PersonWindowModel

PIPELINE = ROOT / "pipelines" / "virat-annotations.yaml"


def laughs(levels: int = 9) -> str:
    """The "billion laughs" in one flow list: each level nine aliases of the one before
    (about 600 bytes for nine levels, 9**9 strings once expanded)."""
    items = ['&l0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, levels):
        items.append(f"&l{i} [" + ",".join([f"*l{i - 1}"] * 9) + "]")
    return "[" + ", ".join(items) + "]"


def pipeline_with_wait_for(path, value: str) -> None:
    """The shipped annotations pipeline, its source waiting for ``value`` (YAML text)."""
    text = PIPELINE.read_text()
    assert "      parser_shards: 1\n" in text
    path.write_text(text.replace("      parser_shards: 1\n",
                                 f"      parser_shards: 1\n      wait_for: {value}\n", 1))


def _peak(fn, *args):
    tracemalloc.start()
    try:
        try:
            fn(*args)
        except Exception as exc:  # what it raised, with the memory it took to get there
            return exc, tracemalloc.get_traced_memory()[1]
        return None, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


# --- YAML ------------------------------------------------------------------------------

def test_an_alias_bomb_in_wait_for_is_refused_at_once(tmp_path, capsys):
    path = tmp_path / "bomb.yaml"
    pipeline_with_wait_for(path, laughs())
    assert len(laughs()) < 700
    error, peak = _peak(load_pipeline, path)
    assert isinstance(error, PipelineError)
    assert str(error).startswith(str(path)) and f"more than {safe_yaml.MAX_NODES}" in str(error)
    assert peak < 4 * 1024 * 1024
    assert main(["run", str(path)]) == 2
    assert f"{path}: its aliases expand to more than" in capsys.readouterr().err


def test_too_many_aliases_are_refused(tmp_path):
    path = tmp_path / "many.yaml"
    pipeline_with_wait_for(path, "[&p parser, " + ", ".join(["*p"] * 101) + "]")
    with pytest.raises(PipelineError, match=f"more than {safe_yaml.MAX_ALIASES} YAML aliases"):
        load_pipeline(path)
    pipeline_with_wait_for(path, "[&p parser, *p]")  # a few are fine
    assert load_pipeline(path).node("annotations").parameters["wait_for"] == ["parser"] * 2


def test_deep_and_recursive_yaml_are_errors_not_tracebacks(tmp_path):
    deep = tmp_path / "deep.yaml"
    deep.write_text("a: " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(PipelineError, match=f"{deep}: nested more than 64 levels deep"):
        load_pipeline(deep)
    loop = tmp_path / "loop.yaml"
    loop.write_text("a: &a [1, *a]\n")
    with pytest.raises(PipelineError, match="refers to a node that contains it"):
        load_pipeline(loop)


def test_service_config_and_security_files_have_the_same_limits(tmp_path):
    path = tmp_path / "conf.yaml"
    path.write_text(f"labels: {laughs()}\n")
    with pytest.raises(ConfigError, match=f"{path}: its aliases expand"):
        load_config(ServiceConfig, ["--config", str(path)], {})
    path.write_text("security:\n  x: " + "[" * 1000 + "]" * 1000 + "\n")
    with pytest.raises(SecurityError, match="nested more than 64 levels"):
        load_security_file(path)


def test_ordinary_yaml_with_a_few_aliases_still_loads():
    text = "base: &b {a: 1, b: [1, 2]}\nx: *b\ny: *b\n"
    assert safe_yaml.load(text, "t.yaml") == {"base": {"a": 1, "b": [1, 2]},
                                              "x": {"a": 1, "b": [1, 2]},
                                              "y": {"a": 1, "b": [1, 2]}}
    assert load_pipeline(PIPELINE).nodes  # every shipped pipeline is far from the limits
    for path in (ROOT / "pipelines").glob("*.yaml"):
        load_pipeline(path)


# --- model files -----------------------------------------------------------------------

def npz_declaring(path, names: list[str], shape: tuple[int, ...]) -> None:
    """An .npz whose members declare ``shape`` (float64) but hold no data: a few hundred
    bytes that ask np.load for ``prod(shape) * 8`` bytes each."""
    with zipfile.ZipFile(path, "w") as archive:
        for name in names:
            header = io.BytesIO()
            np.lib.format.write_array_header_1_0(
                header, {"descr": "<f8", "fortran_order": False, "shape": shape})
            archive.writestr(f"{name}.npy", header.getvalue())  # magic included


def test_a_person_model_declaring_huge_arrays_is_refused_before_loading(tmp_path):
    model = tmp_path / "m"
    shutil.copytree(ROOT / "models" / "person-windows", model)
    npz_declaring(model / "arrays.npz", ["mean", "scale", "w1", "b1", "w2", "b2"],
                  (50_000, 10_000))  # 4 GB each
    error, peak = _peak(PersonWindowModel.load, model)
    assert isinstance(error, ValueError)
    assert str(error).startswith(str(model / "arrays.npz"))
    assert f"more than {MAX_ARRAY_BYTES} bytes" in str(error)
    assert peak < 1024 * 1024


def test_a_detector_model_declaring_huge_arrays_is_refused_before_loading(tmp_path):
    model = tmp_path / "m"
    shutil.copytree(ROOT / "models" / "svm-synthetic", model)
    npz_declaring(model / "arrays.npz", ["mean"], (MAX_ARRAY_BYTES // 8 + 1,))
    with pytest.raises(ModelError, match=f"arrays.npz: .* more than {MAX_ARRAY_BYTES} bytes"):
        load_detector(model)


def test_the_shipped_models_are_within_the_limits():
    assert PersonWindowModel.load(ROOT / "models" / "person-windows")
    for name in ("svm-synthetic", "hmm-synthetic"):
        assert load_detector(ROOT / "models" / name)


@pytest.mark.parametrize("which", ["person-windows", "svm-synthetic"])
def test_deeply_nested_model_json_is_an_error_naming_the_file(tmp_path, which):
    model = tmp_path / "m"
    shutil.copytree(ROOT / "models" / which, model)
    (model / "model.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ValueError, match="nested too deeply") as caught:
        if which == "person-windows":
            PersonWindowModel.load(model)
        else:
            load_detector(model)
    assert str(model / "model.json") in str(caught.value)
