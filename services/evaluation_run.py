"""One (policy, seed, clip) run of `stare.services.evaluation` through the service
processes: `run_clip_via_zenoh` starts the four nodes of `_pipeline` under a
`stare.services.launcher.run.Launcher` (no restarts) on a camera of their own, collects the
run's messages (`_Collector`) and returns what `stare.evaluation.annotations.run_clip`
returns, or raises `ZenohRunError` when the numbers could differ from the in-process run
(see `stare.services.evaluation`'s docstring). Re-exported by `stare.services.evaluation`.
"""

from __future__ import annotations

import io
import os
import threading
import time
from collections.abc import Mapping, Sequence

from stare.evaluation.annotations import CONFIDENT, zero_clock
from stare.evaluation.inputs import DEFAULT_DETECTOR
from stare.evaluation.scores import TrackResult
from stare.virat import Clip

#: Node output that means a run did not follow the lockstep loop exactly.
_BAD_LINES = ("no BeliefsDone(", "decided without the step", "no answer of the detector",
              "Traceback", "handler of")
#: Seconds to wait for the subscriber's last messages after the source finished.
_DRAIN_S = 10.0


class ZenohRunError(RuntimeError):
    """A run over Zenoh failed or may not match the in-process loop (see
    `stare.services.evaluation`)."""


class _Collector:
    """Subscribes to one camera's loop messages; thread-safe lists of the decoded ones."""

    def __init__(self, session, camera: str) -> None:
        from stare.schemas import codec, keys
        from stare.schemas.messages import ActivityBelief, AttentionDecision, StepTracks, TrackEnded

        self.lock = threading.Lock()
        self.got: dict[type, list] = {t: [] for t in (StepTracks, AttentionDecision,
                                                      ActivityBelief, TrackEnded)}
        self.errors: list[str] = []

        def callback(type_):
            def on_sample(sample) -> None:
                try:
                    msg = codec.decode(sample.payload, type_)
                except codec.DecodeError as exc:
                    with self.lock:
                        self.errors.append(str(exc))
                    return
                with self.lock:
                    self.got[type_].append(msg)
            return on_sample

        self.subs = [
            session.declare_subscriber(keys.tracks(camera), callback(StepTracks)),
            session.declare_subscriber(keys.attention(camera), callback(AttentionDecision)),
            session.declare_subscriber(keys.belief_all(camera), callback(ActivityBelief)),
            session.declare_subscriber(keys.track_ended(camera), callback(TrackEnded)),
        ]

    def __getitem__(self, type_) -> list:
        with self.lock:
            return list(self.got[type_])

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


def _child_env() -> dict[str, str]:
    """The environment of the nodes: no STARE_*/ZENOH_*/RUST_LOG settings, so the flags
    alone decide (the same arguments give the same report)."""
    return {k: v for k, v in os.environ.items()
            if not k.startswith(("STARE_", "ZENOH_")) and k != "RUST_LOG"}


def _pipeline(camera: str, annotations: str, clip_index: int, grammars: str, policy: str,
              seed: int, *, budget: int, min_mi: float, step_frames: int, prune: float,
              max_states: int | None, confusion: str, detector: Mapping[str, float],
              timeout: float, observation: str = "soft", beam: Mapping | None = None):
    from stare.attention.policies import make_policy
    from stare.services.pipeline import Node, Pipeline

    source = {"annotations": annotations, "clip_index": clip_index, "step_frames": step_frames,
              "lockstep": True, "parser_shards": 1, "step_timeout": timeout,
              "start_timeout": timeout}
    attention = {"policy": policy, "budget": budget, "min_mi": float(min_mi), "seed": seed,
                 "clip_index": clip_index, "belief_wait": timeout}
    simdetector = {"annotations": annotations, "clip_index": clip_index,
                   "step_frames": step_frames, "seed": seed,
                   **{k: float(v) for k, v in detector.items()}}
    parser = {"grammars": grammars, "shard": "0/1", "prune": float(prune),
              "max_states": max_states, "confusion": confusion, "observation": observation,
              "substitution_rate": float(detector["substitution_rate"]), "viterbi": False,
              "step_timeout": timeout / 2, "information": make_policy(policy).information,
              **(beam or {})}
    return Pipeline((Node("annotations", "annotations", source),
                     Node("attention", "attention", attention),
                     Node("simdetector", "simdetector", simdetector),
                     Node("parser", "parser", parser)), source="annotations", camera=camera)


def run_clip_via_zenoh(session, endpoint: str, camera: str, clip: Clip, clip_index: int,
                       annotations: str, grammars: str, names: Sequence[str], policy: str,
                       seed: int, *, budget: int = 1, min_mi: float = 0.0,
                       step_frames: int = 15, detector: Mapping[str, float] | None = None,
                       confusion: str = "detector", prune: float = 1e-12,
                       max_states: int | None = None, confident: float = CONFIDENT,
                       run_timeout: float = 300.0, observation: str = "soft",
                       beam: Mapping | None = None,
                       ) -> tuple[list[TrackResult], dict[str, int]]:
    """One clip under one policy and seed through the service processes on ``camera``
    (clip ``clip_index`` of the directory ``annotations``); what
    `stare.evaluation.annotations.run_clip`
    returns. ``session`` is this process's session on the router at ``endpoint``."""
    from stare.loop.handlers import AnnotationSourceHandler
    from stare.schemas.messages import ActivityBelief, AttentionDecision, StepTracks, TrackEnded
    from stare.services.launcher.run import Launcher

    settings = dict(DEFAULT_DETECTOR if detector is None else detector)
    source = AnnotationSourceHandler(clip, camera, step_frames, clock=zero_clock)
    pipeline = _pipeline(camera, annotations, clip_index, grammars, policy, seed,
                         budget=budget, min_mi=min_mi, step_frames=step_frames, prune=prune,
                         max_states=max_states, confusion=confusion, detector=settings,
                         timeout=run_timeout, observation=observation, beam=beam)
    out = io.StringIO()
    collector = _Collector(session, camera)
    launcher = Launcher(pipeline, connect=endpoint, max_restarts=0, out=out,
                        env=_child_env())
    timed_out = threading.Event()

    def on_timeout() -> None:
        timed_out.set()
        launcher.stop()

    timer = threading.Timer(run_timeout, on_timeout)
    timer.daemon = True
    try:
        timer.start()
        rc = launcher.run()
        timer.cancel()
        where = f"{clip.name} (clip {clip_index}), policy {policy}, seed {seed}"
        if timed_out.is_set():
            raise ZenohRunError(f"{where}: the run took over {run_timeout:g} s\n"
                                + out.getvalue())
        if rc != 0:
            raise ZenohRunError(f"{where}: the pipeline exited with {rc}\n" + out.getvalue())
        expected_steps = sum(len(source.live_at(s)) for s in range(source.n_steps))

        def complete() -> bool:
            return (len(collector[StepTracks]) >= source.n_steps
                    and len(collector[AttentionDecision]) >= source.n_steps
                    and len(collector[ActivityBelief]) >= expected_steps
                    and len(collector[TrackEnded]) >= len(source.spans))

        deadline = time.monotonic() + _DRAIN_S
        while not complete() and time.monotonic() < deadline:
            time.sleep(0.01)
        text = out.getvalue()
        bad = [line for line in text.splitlines() if any(b in line for b in _BAD_LINES)]
        if bad or collector.errors:
            raise ZenohRunError(f"{where}: the loop did not run in lockstep:\n"
                                + "\n".join(bad + collector.errors))
        tracks = {m.step: m for m in collector[StepTracks]}
        decisions = {m.step: m for m in collector[AttentionDecision]}
        beliefs = {(m.track_id, m.step): m for m in collector[ActivityBelief]}
        ended = {m.track_id: m for m in collector[TrackEnded]}
        if (sorted(tracks) != list(range(source.n_steps)) or sorted(decisions) != sorted(tracks)
                or len(beliefs) != expected_steps or sorted(ended) != sorted(source.spans)):
            raise ZenohRunError(
                f"{where}: messages are missing: {len(tracks)}/{source.n_steps} StepTracks, "
                f"{len(decisions)}/{source.n_steps} decisions, {len(beliefs)}/"
                f"{expected_steps} beliefs, {len(ended)}/{len(source.spans)} ended tracks\n"
                + text)
        if any(m.reinitialised for m in ended.values()):
            raise ZenohRunError(f"{where}: a track's belief was reinitialised\n{text}")
    finally:
        timer.cancel()
        collector.close()

    # Steps until confident, as run_clip counts them: the track's beliefs in step order.
    first_confident: dict[int, int] = {}
    for track_id, truth in source.activities.items():
        if truth not in names:
            continue
        steps = sorted(s for t, s in beliefs if t == track_id)
        for n, step in enumerate(steps, 1):
            belief = beliefs[track_id, step]
            if belief.posterior[belief.grammars.index(truth)] > confident:
                first_confident[track_id] = n
                break
    results = []
    for track_id in sorted(ended):
        msg = ended[track_id]
        results.append(TrackResult(
            clip=clip.name, track_id=track_id, activity=source.activities[track_id],
            final_posterior=dict(zip(msg.grammars, msg.final_posterior, strict=True)),
            best=msg.best, n_steps=msg.n_steps, n_observed=msg.n_observed,
            steps_to_confident=first_confident.get(track_id, msg.n_steps),
            confident=track_id in first_confident))
    counts = {"detector_calls": sum(len(d.chosen_track_ids) for d in decisions.values()),
              "track_steps": sum(len(t.tracks) for t in tracks.values()),
              "steps": source.n_steps}
    return results, counts

