"""Pipeline files: which service processes to start, with which parameters.

A pipeline file is YAML::

    camera: cam0            # passed to every node as --camera (unless it sets its own)
    source: annotations     # the node whose exit 0 ends the run (default: the first)
    nodes:
      - id: annotations     # unique, [A-Za-z0-9_-]
        service: annotations             # a name of SERVICES
        parameters: {step_frames: 15}    # the service's config fields (see --help)
        reads: [stare/cam0/beliefs-done] # documentation, checked by `check_keys`
        writes: [stare/cam0/tracks]

Parameters become flags: ``step_frames: 15`` -> ``--step-frames 15``, ``true``/``false``
-> ``--name``/``--no-name``, a list -> the flag repeated, ``null`` -> left out.
`apply_sets` overrides them with ``node.param=value`` strings (the value read as YAML),
then resolves references: a value that is exactly ``${node.param}`` is that node's
parameter (after the overrides; no chains);
`check_parameters` validates every node's parameters against its service's config class.
Relative paths in the parameters of `PATH_PARAMETERS` (inputs and outputs alike) are
relative to the pipeline file's directory when written in the file, as in a Compose file,
and to the working directory when given on the command line (``--set``), as any command
line path is; both are made absolute, since the node processes may run anywhere. This
module does not import zenoh; `config_class` imports the service module (which does).
"""

from __future__ import annotations

import dataclasses
import importlib
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stare.services.runtime.config import ConfigError, load_config

#: Service name -> (module, config class name).
SERVICES: dict[str, tuple[str, str]] = {
    "annotations": ("stare.services.annotations", "AnnotationsConfig"),
    "simdetector": ("stare.services.simdetector", "SimDetectorConfig"),
    "parser": ("stare.services.parser", "ParserConfig"),
    "attention": ("stare.services.attention", "AttentionConfig"),
    "recorder": ("stare.services.recorder", "RecorderConfig"),
    "viewer": ("stare.services.viewer", "ViewerConfig"),
    "ingest": ("stare.services.ingest", "IngestConfig"),
    "tracker": ("stare.services.tracker", "TrackerConfig"),
    "eptz": ("stare.services.eptz", "EptzConfig"),
    "detector": ("stare.services.detector", "DetectorConfig"),
    "replay": ("stare.services.replay", "ReplayConfig"),
}

#: Parameters that name files or directories, inputs and outputs alike.
PATH_PARAMETERS = frozenset({"annotations", "grammars", "zenoh_config", "password_file",
                             "tls_root_ca", "tls_certificate", "tls_private_key",
                             "model", "confusion_file", "person_model", "out", "save",
                             "recording"})

_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")


class PipelineError(ValueError):
    """A bad pipeline file or override; the message names the node and parameter."""


@dataclass(frozen=True)
class Node:
    id: str
    service: str
    parameters: dict[str, Any] = field(default_factory=dict)
    reads: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()

    @property
    def module(self) -> str:
        return SERVICES[self.service][0]


@dataclass(frozen=True)
class Pipeline:
    nodes: tuple[Node, ...]
    source: str
    camera: str | None = None
    path: str = "<pipeline>"
    security: Any = None  # stare.services.runtime.security.Security: access control (None: none)

    def node(self, node_id: str) -> Node:
        for n in self.nodes:
            if n.id == node_id:
                return n
        raise PipelineError(f"{self.path}: no node {node_id!r}; nodes: "
                            f"{', '.join(n.id for n in self.nodes)}")


def _strings(value: Any, where: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise PipelineError(f"{where}: expected a list of key expressions")
    return tuple(value)


def parse_pipeline(data: Any, path: str = "<pipeline>") -> Pipeline:
    """A `Pipeline` from parsed YAML; `PipelineError` on anything malformed."""
    if not isinstance(data, dict):
        raise PipelineError(f"{path}: expected a mapping with 'nodes'")
    unknown = sorted(set(data) - {"nodes", "source", "camera", "security"})
    if unknown:
        raise PipelineError(f"{path}: unknown top-level key {unknown[0]!r} "
                            "(valid: camera, nodes, security, source)")
    raw = data.get("nodes")
    if not isinstance(raw, list) or not raw:
        raise PipelineError(f"{path}: 'nodes' must be a non-empty list")
    nodes = []
    for i, item in enumerate(raw):
        where = f"{path}: nodes[{i}]"
        if not isinstance(item, dict):
            raise PipelineError(f"{where}: expected a mapping")
        bad = sorted(set(item) - {"id", "service", "parameters", "reads", "writes"})
        if bad:
            raise PipelineError(f"{where}: unknown key {bad[0]!r} "
                                "(valid: id, service, parameters, reads, writes)")
        node_id, service = item.get("id"), item.get("service")
        if not isinstance(node_id, str) or not _ID.fullmatch(node_id):
            raise PipelineError(f"{where}: 'id' must be 1-64 characters of [A-Za-z0-9_-]")
        if service not in SERVICES:
            raise PipelineError(f"{where} ({node_id}): unknown service {service!r}; "
                                f"services: {', '.join(SERVICES)}")
        params = item.get("parameters") or {}
        if not isinstance(params, dict):
            raise PipelineError(f"{where} ({node_id}): 'parameters' must be a mapping")
        nodes.append(Node(node_id, service, {str(k).replace("-", "_"): v
                                             for k, v in params.items()},
                          _strings(item.get("reads"), f"{where}.reads"),
                          _strings(item.get("writes"), f"{where}.writes")))
    ids = [n.id for n in nodes]
    if len(set(ids)) != len(ids):
        raise PipelineError(f"{path}: node ids must be unique, got {ids}")
    source = data.get("source", ids[0])
    if source not in ids:
        raise PipelineError(f"{path}: source {source!r} is not a node id")
    camera = data.get("camera")
    if camera is not None and not (isinstance(camera, str) and _ID.fullmatch(camera)):
        raise PipelineError(f"{path}: bad camera {camera!r}")
    security = None
    if "security" in data:
        from stare.services.runtime.security import SecurityError, parse_security, with_roles

        try:
            security = with_roles(parse_security(data["security"], f"{path}: security", ids),
                                  [(n.id, n.service, n.writes) for n in nodes])
        except SecurityError as exc:
            raise PipelineError(str(exc)) from None
    return Pipeline(tuple(nodes), source, camera, path, security)


def load_pipeline(path: str | Path) -> Pipeline:
    from stare.services.runtime import safe_yaml

    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise PipelineError(f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        data = safe_yaml.load(text, str(path))  # aliases, depth and size bounded
    except safe_yaml.YamlLimitError as exc:
        raise PipelineError(str(exc)) from None
    pipeline = parse_pipeline(data, str(path))
    return _absolute_paths(pipeline, Path(path).resolve().parent)


def _absolute(value: Any, base: Path) -> Any:
    if isinstance(value, list):
        return [_absolute(v, base) for v in value]
    if isinstance(value, str) and value and not _REF.fullmatch(value.strip()):
        return str((base / value).resolve())
    return value


def _absolute_paths(pipeline: Pipeline, base: Path) -> Pipeline:
    security = pipeline.security and pipeline.security.resolved(base)
    return dataclasses.replace(pipeline, security=security, nodes=tuple(
        dataclasses.replace(n, parameters={
            k: _absolute(v, base) if k in PATH_PARAMETERS else v
            for k, v in n.parameters.items()}) for n in pipeline.nodes))


def config_class(service: str) -> type:
    module, name = SERVICES[service]
    return getattr(importlib.import_module(module), name)


def parameter_names(service: str) -> list[str]:
    cls = config_class(service)
    fixed = getattr(cls, "FIXED", frozenset())
    return sorted(f.name for f in dataclasses.fields(cls) if f.name not in fixed)


def apply_sets(pipeline: Pipeline, sets: Sequence[str]) -> Pipeline:
    """``node.param=value`` overrides; an unknown node or parameter is a `PipelineError`."""
    import yaml

    nodes = {n.id: dict(n.parameters) for n in pipeline.nodes}
    for item in sets:
        target, sep, text = item.partition("=")
        node_id, dot, param = target.strip().partition(".")
        if not sep or not dot or not param:
            raise PipelineError(f"--set {item!r}: expected NODE.PARAM=VALUE")
        node = pipeline.node(node_id)
        param = param.replace("-", "_")
        valid = parameter_names(node.service)
        if param not in valid:
            raise PipelineError(f"--set {item!r}: node {node_id!r} ({node.service}) has no "
                                f"parameter {param!r}; valid: {', '.join(valid)}")
        try:
            value = yaml.safe_load(text) if text.strip() else None
        except yaml.YAMLError:
            value = text
        if param in PATH_PARAMETERS:
            value = _absolute(value, Path.cwd())
        nodes[node_id][param] = value
    resolved = {}
    for node_id, params in nodes.items():
        resolved[node_id] = {k: _resolve(v, nodes, f"node {node_id!r} parameter {k!r}")
                             for k, v in params.items()}
    return dataclasses.replace(pipeline, nodes=tuple(
        dataclasses.replace(n, parameters=resolved[n.id]) for n in pipeline.nodes))


_REF = re.compile(r"\$\{([A-Za-z0-9_-]+)\.([A-Za-z0-9_-]+)\}")


def _resolve(value: Any, nodes: Mapping[str, Mapping[str, Any]], where: str) -> Any:
    if not isinstance(value, str):
        return value
    m = _REF.fullmatch(value.strip())
    if m is None:
        return value
    node_id, param = m.group(1), m.group(2).replace("-", "_")
    if node_id not in nodes or param not in nodes[node_id]:
        raise PipelineError(f"{where}: {value} refers to no parameter of the pipeline")
    return nodes[node_id][param]


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def node_argv(node: Node, camera: str | None = None) -> list[str]:
    """The node's parameters as command-line flags."""
    params = dict(node.parameters)
    if camera is not None:
        params.setdefault("camera", camera)
    argv: list[str] = []
    for name, value in params.items():
        if value is None:
            continue
        if isinstance(value, bool):
            argv.append(_flag(name) if value else "--no-" + name.replace("_", "-"))
        elif isinstance(value, list | tuple):
            for v in value:
                argv += [_flag(name), str(v)]
        else:
            argv += [_flag(name), str(value)]
    return argv


def check_parameters(pipeline: Pipeline, extra: Sequence[str] = ()) -> None:
    """Every node's parameters (plus ``extra`` flags) load as its service's config."""
    for node in pipeline.nodes:
        valid = parameter_names(node.service)
        for name in node.parameters:
            if name not in valid:
                raise PipelineError(f"{pipeline.path}: node {node.id!r} ({node.service}) has "
                                    f"no parameter {name!r}; valid: {', '.join(valid)}")
        try:
            load_config(config_class(node.service),
                        node_argv(node, pipeline.camera) + list(extra), env={})
        except ConfigError as exc:
            raise PipelineError(f"node {node.id!r} ({node.service}): {exc}") from None


def _chunks_intersect(a: list[str], b: list[str]) -> bool:
    if not a or not b:
        return not a and not b or a == ["**"] or b == ["**"]
    if a[0] == "**":
        return _chunks_intersect(a[1:], b) or _chunks_intersect(a, b[1:])
    if b[0] == "**":
        return _chunks_intersect(b, a)
    if a[0] == b[0] or "*" in (a[0], b[0]):
        return _chunks_intersect(a[1:], b[1:])
    return False


def keys_intersect(a: str, b: str) -> bool:
    """Whether two key expressions (``*`` = one chunk, ``**`` = any) can match one key."""
    return _chunks_intersect(a.split("/"), b.split("/"))


def check_keys(pipeline: Pipeline) -> list[str]:
    """Problems: every key a node reads needs another node that writes a matching key."""
    problems = []
    for node in pipeline.nodes:
        for key in node.reads:
            producers = [n.id for n in pipeline.nodes if n.id != node.id
                         and any(keys_intersect(key, w) for w in n.writes)]
            if not producers:
                problems.append(f"node {node.id!r} reads {key} but no node writes it")
    return problems


def producers(pipeline: Pipeline) -> Mapping[str, list[str]]:
    """Written key -> the nodes that write it."""
    out: dict[str, list[str]] = {}
    for node in pipeline.nodes:
        for key in node.writes:
            out.setdefault(key, []).append(node.id)
    return out


def _node(pipeline, service: str) -> dict:
    found = [n for n in pipeline.nodes if n.service == service]
    return dict(found[0].parameters) if found else {}


def pixel_settings(path: str | Path) -> dict:
    """What `stare.evaluation.pixels.evaluate_pixels` takes from a pipeline file (references
    resolved, paths absolute): the first node of each service gives
    ``grammars``, ``prune``, ``max_states``, ``observation`` (parser), ``model``
    (detector), ``budget``,
    ``min_mi``, ``phase_weight`` (attention), and the `PixelSettings` fields ``step_frames``,
    ``preview_scale``, ``preview_quality``, ``preview_every`` (ingest), ``crop_size``,
    ``margin``,
    ``std_gain``, ``crop_every``, ``crop_quality`` (eptz; None when its ``crop_encoding``
    is ``bgr8``), ``min_hits``, ``max_misses``, ``person_model`` (tracker). Keys absent
    from the file are absent here. `PipelineError` names the file."""
    pipeline = apply_sets(load_pipeline(path), [])
    out: dict = {}
    wanted = {"parser": ("grammars", "prune", "max_states", "observation"),
              "detector": ("model",),
              "attention": ("budget", "min_mi", "phase_weight"),
              "ingest": ("step_frames", "preview_scale", "preview_quality", "preview_every"),
              "eptz": ("crop_size", "margin", "std_gain", "crop_every", "crop_encoding",
                       "crop_quality"),
              "tracker": ("min_hits", "max_misses", "person_model")}
    for service, names in wanted.items():
        params = _node(pipeline, service)
        out.update({k: params[k] for k in names if params.get(k) is not None})
    if out.pop("crop_encoding", "jpeg") != "jpeg":  # raw crops: no JPEG round trip
        out["crop_quality"] = None
    if isinstance(out.get("crop_size"), str):
        w, _, h = out["crop_size"].lower().partition("x")
        out["crop_size"] = (int(w), int(h))
    return out
