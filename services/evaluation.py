"""The evaluation of `stare.evaluation.annotations`, run through the real service processes
over Zenoh.

`evaluate_via_zenoh` takes the arguments of `stare.evaluation.annotations.evaluate` and returns the
same report, number for number, but each (policy, seed, clip) run is the attention loop
as separate processes: one router on a free loopback port for the whole evaluation (or
``connect``), and per run the four services (`stare.services.launcher.Launcher`, no restarts)
on a camera of their own, with the parameters the in-process evaluator uses: the policy,
budget, min_mi, seed and clip index (the detector's and the random policy's seeds are
derived from them the same way), step_frames, prune, max_states, the detector settings
and the beliefs' confusion model (``detector``: from the substitution rate, or
``identity``), lockstep, one parser shard, no Viterbi parse.

A subscriber of this process collects the run's `StepTracks` (track-steps), its
`AttentionDecision` (detector calls), every `ActivityBelief` (steps until confident) and
the `TrackEnded` messages (final posteriors); the tracks are scored and summarised by
`stare.evaluation.annotations`'s own functions. The services read the clips from a temporary
directory
of symbolic links named so that clip ``k`` of the evaluation is clip ``k`` of the
directory (``--clip-index k``). The progress bar counts runs, not steps.

A run whose numbers could differ from the in-process ones raises `ZenohRunError`: a node
that crashed (no restart: a restarted parser reinitialises beliefs), a step timeout or a
decision made without the previous beliefs (seen in the nodes' output), a lost message, a
reinitialised track, or a run longer than ``run_timeout`` seconds. Not supported (an
`EvaluationError`): ``priors``, a confusion matrix given as an array, grammars other than a
directory or one ``.scfg`` file.
"""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from stare.attention.policies import POLICIES
from stare.evaluation.annotations import CONFIDENT, clip_summary, zero_clock
from stare.evaluation.inputs import (
    DEFAULT_DETECTOR,
    EvaluationError,
    check_observation,
    check_run_arguments,
)
from stare.evaluation.scores import TrackResult, run_settings, score_tracks, summarise_seeds
from stare.loop.inputs import load_clips, load_grammars
from stare.virat import EVENTS_SUFFIX, MAPPING_SUFFIX, OBJECTS_SUFFIX, Clip

__all__ = ["ZenohRunError", "evaluate_via_zenoh", "run_clip_via_zenoh"]

#: Node output that means a run did not follow the lockstep loop exactly.
_BAD_LINES = ("no BeliefsDone(", "decided without the step", "no answer of the detector",
              "Traceback", "handler of")
#: Seconds to wait for the subscriber's last messages after the source finished.
_DRAIN_S = 10.0


class ZenohRunError(RuntimeError):
    """A run over Zenoh failed or may not match the in-process loop (see the module doc)."""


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


def _link_clips(clip_list: Sequence[Clip], directory: Path) -> Path:
    """Symbolic links to the clips' files, clip ``k`` named ``{k:06d}`` (sorted order)."""
    for k, clip in enumerate(clip_list):
        if clip.files is None:
            raise EvaluationError(f"clip {clip.name!r} has no files: the services over Zenoh "
                                  "read clips from annotation files")
        for path, suffix in ((clip.files.objects, OBJECTS_SUFFIX),
                             (clip.files.events, EVENTS_SUFFIX),
                             (clip.files.mapping, MAPPING_SUFFIX)):
            if path is not None:
                (directory / f"{k:06d}{suffix}").symlink_to(Path(path).resolve())
    return directory


def _pipeline(camera: str, annotations: str, clip_index: int, grammars: str, policy: str,
              seed: int, *, budget: int, min_mi: float, step_frames: int, prune: float,
              max_states: int | None, confusion: str, detector: Mapping[str, float],
              timeout: float, observation: str = "soft"):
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
              "step_timeout": timeout / 2, "information": make_policy(policy).information}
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
                       ) -> tuple[list[TrackResult], dict[str, int]]:
    """One clip under one policy and seed through the service processes on ``camera``
    (clip ``clip_index`` of the directory ``annotations``); what
    `stare.evaluation.annotations.run_clip`
    returns. ``session`` is this process's session on the router at ``endpoint``."""
    from stare.loop.handlers import AnnotationSourceHandler
    from stare.schemas.messages import ActivityBelief, AttentionDecision, StepTracks, TrackEnded
    from stare.services.launcher import Launcher

    settings = dict(DEFAULT_DETECTOR if detector is None else detector)
    source = AnnotationSourceHandler(clip, camera, step_frames, clock=zero_clock)
    pipeline = _pipeline(camera, annotations, clip_index, grammars, policy, seed,
                         budget=budget, min_mi=min_mi, step_frames=step_frames, prune=prune,
                         max_states=max_states, confusion=confusion, detector=settings,
                         timeout=run_timeout, observation=observation)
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


def _start_router(python: str) -> tuple[subprocess.Popen, str]:
    from stare.services.launcher import free_port, port_accepts

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    env = _child_env()
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [root, env.get("PYTHONPATH")]))
    proc = subprocess.Popen([python, "-m", "stare.services.router", "--listen", endpoint], env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 10.0
    while not port_accepts(port):
        if proc.poll() is not None or time.monotonic() > deadline:
            _stop(proc)
            raise ZenohRunError(f"the router did not listen on {endpoint}: "
                                f"{proc.stderr.read() if proc.stderr else ''}")
        time.sleep(0.02)
    return proc, endpoint


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
    if proc.stderr:
        proc.stderr.close()


def evaluate_via_zenoh(
    clips: Sequence[Clip] | str | Path,
    grammars: str | Path,
    policies: Sequence[str] = POLICIES,
    budget: int = 1,
    seeds: int | Sequence[int] = 5,
    step_frames: int = 15,
    *,
    min_mi: float = 0.0,
    prune: float = 1e-12,
    max_states: int | None = None,
    priors: Mapping[str, float] | None = None,
    confusion: str | np.ndarray | None = "detector",
    detector: Mapping[str, float] | None = None,
    confident: float = CONFIDENT,
    progress: bool = True,
    connect: str | None = None,
    run_timeout: float = 300.0,
    python: str = sys.executable,
    observation: str = "soft",
) -> dict:
    """`stare.evaluation.annotations.evaluate` through the service processes (see the module
    docstring);
    the same report. ``connect``: an existing router's endpoint instead of starting one.
    ``run_timeout``: seconds one (policy, seed, clip) run may take."""
    if priors:
        raise EvaluationError("priors are not supported over Zenoh (the parser service "
                              "has no priors setting)")
    if not isinstance(grammars, str | Path):
        raise EvaluationError("over Zenoh, grammars must be a directory or one .scfg file")
    if confusion is None:
        confusion = "identity"
    if not isinstance(confusion, str) or confusion not in ("detector", "identity"):
        raise EvaluationError("over Zenoh, confusion must be 'detector', 'identity' or None")
    check_observation(observation, confusion)
    clip_list = load_clips(clips)
    compiled = load_grammars(grammars)
    names = tuple(c.grammar.name for c in compiled)
    policies, budget, step_frames, seed_list, settings_detector = check_run_arguments(
        policies, budget, step_frames, seeds, min_mi, confident, detector)
    grammar_path = str(Path(grammars).resolve())
    unscored = sorted({a for c in clip_list for a in c.activity_labels().values()} - set(names))
    clips_summary = [clip_summary(c, step_frames) for c in clip_list]

    from tqdm import tqdm

    from stare.services.runtime.config import SessionConfig
    from stare.services.runtime.session import SessionError, open_session

    bar = tqdm(total=len(clip_list) * len(policies) * len(seed_list), unit="run",
               desc="stare eval (zenoh)", file=sys.stderr, disable=not progress, leave=False,
               dynamic_ncols=True)
    links = Path(tempfile.mkdtemp(prefix="stare-eval-"))
    router = None
    report_policies: dict[str, dict] = {}
    try:
        annotations = str(_link_clips(clip_list, links))
        if connect is None:
            router, endpoint = _start_router(python)
        else:
            endpoint = connect
        tag = f"ev{os.getpid() % 100_000}"
        run_number = 0
        try:
            opened = open_session(SessionConfig(connect=(endpoint,), connect_timeout=10.0))
        except SessionError as exc:
            raise ZenohRunError(str(exc)) from exc
        with opened as session:
            for policy in policies:
                bar.set_postfix_str(policy)
                per_seed = []
                for seed in seed_list:
                    tracks: list[TrackResult] = []
                    counts: Counter = Counter()
                    for k, clip in enumerate(clip_list):
                        run_number += 1
                        found, c = run_clip_via_zenoh(
                            session, endpoint, f"{tag}-{run_number}", clip, k, annotations,
                            grammar_path, names, policy, seed, budget=budget, min_mi=min_mi,
                            step_frames=step_frames, detector=settings_detector,
                            confusion=confusion, prune=prune, max_states=max_states,
                            confident=confident, run_timeout=run_timeout,
                            observation=observation)
                        tracks += found
                        counts.update(c)
                        bar.update(1)
                    scored = score_tracks(tracks, names, counts)
                    scored["seed"] = seed
                    scored["tracks"] = [t.as_dict() for t in tracks]
                    per_seed.append(scored)
                mean, std = summarise_seeds(per_seed, names)
                report_policies[policy] = {"mean": mean, "std": std, "per_seed": per_seed}
    finally:
        bar.close()
        if router is not None:
            _stop(router)
        shutil.rmtree(links, ignore_errors=True)

    return {
        "settings": run_settings(
            policies=policies, budget=budget, seeds=seed_list, step_frames=step_frames,
            min_mi=min_mi, prune=prune, phase_weight=0.0, observation=observation,
            max_states=max_states, priors=None, confusion=confusion,
            detector=settings_detector, grammars=names, confident=confident,
            unscored=unscored),
        "clips": clips_summary,
        "policies": report_policies,
    }
