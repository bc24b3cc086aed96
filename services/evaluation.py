"""The evaluation of `stare.evaluation.annotations`, run through the real service processes
over Zenoh.

`evaluate_via_zenoh` takes the arguments of `stare.evaluation.annotations.evaluate` and returns the
same report, number for number, but each (policy, seed, clip) run is the attention loop
as separate processes: one router on a free loopback port for the whole evaluation (or
``connect``), and per run the four services (`stare.services.launcher.run.Launcher`, no restarts)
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

One (policy, seed, clip) run, its pipeline and its collector are
`stare.services.evaluation_run`.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from stare.attention.policies import POLICIES
from stare.evaluation.annotations import CONFIDENT, clip_summary
from stare.evaluation.inputs import (
    EvaluationError,
    check_beam,
    check_observation,
    check_run_arguments,
)
from stare.evaluation.scores import TrackResult, run_settings, score_tracks, summarise_seeds
from stare.loop.inputs import load_clips, load_grammars

# One run's side stays importable from here.
from stare.services.evaluation_run import (  # noqa: F401
    _BAD_LINES,
    _DRAIN_S,
    ZenohRunError,
    _child_env,
    _Collector,
    _pipeline,
    run_clip_via_zenoh,
)
from stare.virat import EVENTS_SUFFIX, MAPPING_SUFFIX, OBJECTS_SUFFIX, Clip

__all__ = ["ZenohRunError", "evaluate_via_zenoh", "run_clip_via_zenoh"]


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


def _start_router(python: str) -> tuple[subprocess.Popen, str]:
    from stare.services.launcher.run import free_port, port_accepts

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
    group_prune: float = 0.0,
    merge_origins: bool = False,
) -> dict:
    """`stare.evaluation.annotations.evaluate` through the service processes (see the module
    docstring);
    the same report. ``connect``: an existing router's endpoint instead of starting one.
    ``run_timeout``: seconds one (policy, seed, clip) run may take."""
    beam = check_beam(group_prune, merge_origins)  # the parser service's settings of the name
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
                            observation=observation, beam=beam)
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
            unscored=unscored, **beam),
        "clips": clips_summary,
        "policies": report_policies,
    }
