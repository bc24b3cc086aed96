"""Pipelines edited from the command line: ``stare run PIPELINE.yaml --replay FILE.mcap``
and ``--without NODE``.

`without_nodes` drops nodes (an optional viewer, a recorder) and whatever waited for them.

The replay takes the place of the pipeline's source side, the nodes whose messages the
replay publishes by default (tracks, previews and frames: `SOURCE_SERVICES`; and the
cropper, whose crops it then publishes, when the recording has crops but no frames), and
everything else runs live, so another policy, detector or grammar set can be tried on
the same input. What the replay node needs is read off the pipeline rather than asked
for:

* ``wait_for``: the services of the nodes that remain (what the source would have
  waited for, minus what it replaces);
* ``lockstep``: on when the replaced source ran in lockstep (its ``lockstep``
  parameter, else its service's default), with ``parser_shards`` the number of parser
  nodes, so decisions match a live lockstep run step for step;
* with ``security``: the replay logs in as the replaced source node, so the ACL that let
  the source publish tracks lets the replay do it.

A remaining node's own ``wait_for`` loses the replaced services (they never come up).
This module does not import zenoh.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

from stare.schemas import keys
from stare.services.pipeline import Node, Pipeline, PipelineError, config_class

#: The services whose output the replay publishes (its default ``--keys``).
SOURCE_SERVICES = frozenset({"annotations", "ingest", "tracker"})
REPLAY_ID = "replay"


def replay_into(pipeline: Pipeline, recordings: Sequence[str | Path]) -> Pipeline:
    """``pipeline`` with its source side replaced by a replay node of ``recordings``.

    Paths are made absolute against the working directory (they come from the command
    line). `PipelineError` when the pipeline has no source-side node to replace or
    already has a node called ``replay``."""
    if not recordings:
        raise PipelineError("--replay: give at least one recording")
    crops = _crops_without_frames(recordings)
    stand_in = SOURCE_SERVICES | ({"eptz"} if crops else set())
    replaced = [n for n in pipeline.nodes if n.service in stand_in]
    if not replaced:
        raise PipelineError(f"{pipeline.path}: --replay replaces the source side (nodes of "
                            f"service {', '.join(sorted(SOURCE_SERVICES))}); this pipeline "
                            "has none")
    if any(n.id == REPLAY_ID for n in pipeline.nodes):
        raise PipelineError(f"{pipeline.path}: a node is already called {REPLAY_ID!r}; "
                            "rename it to replay into this pipeline")
    gone = {n.service for n in replaced}
    kept = [_without_waits(n, gone) for n in pipeline.nodes if n.service not in gone]
    source = next((n for n in replaced if n.id == pipeline.source), replaced[0])
    replay = Node(REPLAY_ID, "replay", {
        "recording": [str(Path(r).resolve()) for r in recordings],
        "lockstep": _lockstep(source),
        "parser_shards": max(1, sum(n.service == "parser" for n in kept)),
        "wait_for": sorted({n.service for n in kept}),
        "start_timeout": source.parameters.get("start_timeout", 60.0),
        "step_timeout": source.parameters.get("step_timeout", 10.0),
        **({"keys": [keys.kind_all(k) for k in (keys.Kind.TRACKS, keys.Kind.PREVIEW,
                                                keys.Kind.CROPS)]}
           if any(n.service == "eptz" for n in replaced) else {}),
    }, writes=tuple(w for n in replaced for w in n.writes))
    return dataclasses.replace(pipeline, nodes=(replay, *kept), source=REPLAY_ID,
                               security=_security(pipeline, source))


def _crops_without_frames(recordings: Sequence[str | Path]) -> bool:
    """Whether the recordings hold crops but no full frames (a pixel recording by default:
    83 MB/s of frames are left out). A live cropper would then have nothing to crop, so the
    replay stands in for it too and publishes the recorded crops: the detector and the
    parsers see what they saw live, and the decisions are the live ones."""
    from stare.services.mcap_io.reader import info

    found = set()
    for path in recordings:
        try:
            channels = info(path).channels
        except OSError:
            return False  # the replay itself says what is wrong with the file
        for channel in channels:
            try:
                found.add(keys.parse(channel.topic).kind)
            except ValueError:
                continue
    return keys.Kind.CROPS in found and keys.Kind.FRAMES not in found


def without_nodes(pipeline: Pipeline, node_ids: Sequence[str]) -> Pipeline:
    """``pipeline`` without the named nodes; the remaining nodes' ``wait_for`` lose the
    services no node provides any more. The source cannot be left out."""
    for node_id in node_ids:
        pipeline.node(node_id)  # PipelineError naming the nodes there are
    if pipeline.source in node_ids:
        raise PipelineError(f"--without {pipeline.source}: that node is the source; the run "
                            "ends when it does (use --replay to give another source)")
    kept = [n for n in pipeline.nodes if n.id not in node_ids]
    gone = {n.service for n in pipeline.nodes} - {n.service for n in kept}
    security = pipeline.security
    if security is not None and security.auth is not None:
        security = dataclasses.replace(security, auth=dataclasses.replace(
            security.auth, users={k: v for k, v in security.auth.users.items()
                                  if k not in node_ids}))
    return dataclasses.replace(pipeline, nodes=tuple(_without_waits(n, gone) for n in kept),
                               security=security)


def _lockstep(source: Node) -> bool:
    if "lockstep" in source.parameters:
        return bool(source.parameters["lockstep"])
    field = {f.name: f for f in dataclasses.fields(config_class(source.service))}
    return bool(field["lockstep"].default) if "lockstep" in field else False


def _without_waits(node: Node, gone: set[str]) -> Node:
    waits = node.parameters.get("wait_for")
    if not isinstance(waits, list):
        return node
    return dataclasses.replace(node, parameters={
        **node.parameters, "wait_for": [w for w in waits if w not in gone]})


def _security(pipeline: Pipeline, source: Node):
    security = pipeline.security
    if security is None or security.auth is None:
        return security
    users = {k: v for k, v in security.auth.users.items()
             if k in {n.id for n in pipeline.nodes if n.service not in SOURCE_SERVICES}}
    if source.id not in security.auth.users:
        raise PipelineError(f"{pipeline.path}: security.auth.users has no credentials for "
                            f"{source.id!r}, which the replay would log in as")
    users[REPLAY_ID] = security.auth.users[source.id]
    return dataclasses.replace(security, auth=dataclasses.replace(security.auth, users=users))
