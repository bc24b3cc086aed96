"""The annotation source: plays one VIRAT clip's person tracks as ``StepTracks``.

::

    python -m stare.services.annotations --annotations DIR_OR_PREFIX [--step-frames 15]
        [--lockstep | --no-lockstep --rate-hz 2] [--parser-shards 1] [--connect ...]
    stare service annotations ...

Reads:  ``keys.beliefs_done(camera)`` (`BeliefsDone` of every parser shard);
        the liveliness tokens ``keys.liveliness_all(service)`` of ``--wait-for``.
Writes: ``keys.tracks(camera)`` (`StepTracks`, one per step, ``final=True`` on the last).

Start-up: waits (up to ``--start-timeout`` s) until every service named in
``--wait-for`` is live on this camera (the parser with ``--parser-shards`` instances), so
step 0 is not published into the void. Services of other cameras may share the router, so
only the instances named as these services name themselves by default (`instance_for`:
``SERVICE-CAMERA``, parser shards ``parser-CAMERA-I``; or the bare service name, the
default of services not bound to one camera, such as the recorder) are counted; with
other ``--instance`` names the source waits the whole ``--start-timeout``.

Lockstep (default): step ``t + 1`` is published once every parser shard's
``BeliefsDone(t)`` is in, or ``--step-timeout`` s after step ``t`` (logged; a dead
parser does not hang the loop). ``--no-lockstep`` (live): one step every
``1/--rate-hz`` s, no waiting. After the last step the source waits for its
``BeliefsDone`` (at most ``--step-timeout`` s) and exits 0: end of stream.
"""

from __future__ import annotations

import dataclasses
import logging
import re
import sys
import time
from dataclasses import dataclass

from stare.schemas import keys
from stare.schemas.messages import BeliefsDone
from stare.schemas.types import NAME_MAX_LENGTH
from stare.services.runtime.config import setting
from stare.services.runtime.shell import (
    Service,
    ServiceConfig,
    config_or_exit,
    run_program,
)

log = logging.getLogger("stare.services.annotations")

NAME = "annotations"


@dataclass(frozen=True, kw_only=True)
class AnnotationsConfig(ServiceConfig):
    annotations: str | None = setting(
        None, "VIRAT annotation directory (with one clip, or see --clip-index) or clip prefix")
    clip_index: int = setting(0, "which clip of the directory (sorted), from 0", min=0)
    step_frames: int = setting(15, "video frames per step", min=1, max=100_000)
    lockstep: bool = setting(
        True, "wait for every parser shard's BeliefsDone before the next step "
              "(--no-lockstep: live, at --rate-hz)")
    rate_hz: float = setting(2.0, "steps per second in live mode", min=0.001, max=10_000.0)
    parser_shards: int = setting(1, "number of parser shards to wait for", min=1, max=1024)
    step_timeout: float = setting(
        10.0, "seconds to wait for a step's BeliefsDone before going on", min=0.01, max=3600.0)
    start_timeout: float = setting(
        10.0, "seconds to wait for the --wait-for services at start-up", min=0.0, max=3600.0)
    wait_for: tuple[str, ...] = setting(
        ("attention", "simdetector", "parser"),
        "services that must be live before step 0 (repeatable; '' for none)")

    def __post_init__(self) -> None:
        if not self.annotations:
            raise ValueError("--annotations is required (a VIRAT directory or clip prefix)")


def instance_for(service: str, camera: str, suffix: str = "") -> str:
    """The default instance name of a loop service: ``SERVICE-CAMERA[-SUFFIX]`` (the
    service name alone if that is too long)."""
    name = f"{service}-{camera}" + (f"-{suffix}" if suffix else "")
    return name if len(name) <= NAME_MAX_LENGTH else service


def with_instance(config, service: str, suffix: str = ""):
    """``config`` with `instance_for` as its instance unless one is given."""
    if config.instance:
        return config
    return dataclasses.replace(config, instance=instance_for(service, config.camera, suffix))


def load_source_clip(annotations: str, clip_index: int = 0):
    """The clip ``clip_index`` of ``annotations`` (a directory or a clip prefix)."""
    from stare.loop.inputs import load_clips
    from stare.virat import issue_lines

    clips = load_clips(annotations)
    if not 0 <= clip_index < len(clips):
        raise ValueError(f"clip index {clip_index} is out of range: {annotations} has "
                         f"{len(clips)} clip(s)")
    clip = clips[clip_index]
    for line in issue_lines(clip.issues):  # played as read, but not without saying so
        log.warning("%s: %s: %s", NAME, clip.name, line)
    return clip


def _live_count(svc: Service, service: str, camera: str) -> int:
    """Live instances of ``service`` named for ``camera`` (see `instance_for`), or named
    ``service`` alone (the recorder's default instance: it records every camera)."""
    mine = instance_for(service, camera)
    count = 0
    for reply in svc.session.liveliness().get(keys.liveliness_all(service), timeout=0.5):
        if reply.ok is None:
            continue
        try:
            instance = keys.parse(str(reply.ok.key_expr)).fields.get("instance")
        except ValueError:
            continue
        if instance in (mine, service) or (service == "parser" and isinstance(instance, str)
                                and re.fullmatch(re.escape(mine) + r"-[0-9]+", instance)):
            count += 1
    return count


def _wait_for_peers(svc: Service, config) -> None:
    """Wait up to ``config.start_timeout`` s until every ``config.wait_for`` service is live
    for ``config.camera`` (``config.parser_shards`` parsers, if the config has them): the
    sources (annotations, ingest, tracker, replay) use it before their first step."""
    shards = getattr(config, "parser_shards", 1)
    wanted = {name: (shards if name == "parser" else 1) for name in config.wait_for if name}
    deadline = time.monotonic() + config.start_timeout
    while wanted and not svc.stopping:
        missing = {n: k for n, k in wanted.items()
                   if _live_count(svc, n, config.camera) < k}
        if not missing:
            log.info("%s: every service is live: %s", svc.name, ", ".join(wanted))
            return
        if time.monotonic() > deadline:
            log.warning("%s: still not live after %g s: %s; starting anyway", svc.name,
                        config.start_timeout, ", ".join(missing))
            return
        svc.poll(0.1)


def play(svc: Service, config: AnnotationsConfig) -> int:
    """Publish every step (see the module docstring); the exit status."""
    from stare.loop.handlers import AnnotationSourceHandler

    clip = load_source_clip(config.annotations or "", config.clip_index)
    source = AnnotationSourceHandler(clip, config.camera, config.step_frames)
    done: dict[int, set[int]] = {}

    def on_done(msg: BeliefsDone) -> None:
        done.setdefault(msg.step, set()).add(msg.shard)

    svc.subscribe(keys.beliefs_done(config.camera), on_done)
    _wait_for_peers(svc, config)
    tracks_key = keys.tracks(config.camera)
    log.info("%s: playing %s: %d steps, %d tracks (%s)", NAME, clip.name, source.n_steps,
             len(source.spans), "lockstep" if config.lockstep else f"live {config.rate_hz} Hz")
    period = 1.0 / config.rate_hz
    for step in range(source.n_steps):
        if svc.stopping:
            return 0
        started = time.monotonic()
        svc.publish(tracks_key, source.step_message(step))
        svc.progress(step)
        last = step == source.n_steps - 1
        if config.lockstep or last:
            deadline = started + config.step_timeout
            while len(done.get(step, ())) < config.parser_shards and not svc.stopping:
                if time.monotonic() > deadline:
                    svc.count("step_timeouts")
                    log.warning("%s: no BeliefsDone(%d) from %d of %d parser shard(s) "
                                "within %g s; going on", NAME, step,
                                config.parser_shards - len(done.get(step, ())),
                                config.parser_shards, config.step_timeout)
                    break
                svc.poll(0.01)
            done.pop(step, None)
        else:
            while not svc.stopping and time.monotonic() < started + period:
                svc.poll(max(0.0, min(0.05, started + period - time.monotonic())))
    log.info("%s: end of stream after %d steps", NAME, source.n_steps)
    return 0


def main(config: AnnotationsConfig) -> int:
    config = with_instance(config, NAME)
    return run_program(NAME, config, lambda svc: play(svc, config))


if __name__ == "__main__":
    sys.exit(main(config_or_exit(AnnotationsConfig, prog="python -m stare.services.annotations")))
