"""The attention service: which tracks the detector looks at in each step.

::

    python -m stare.services.attention [--policy mmia|mea|all|random|round-robin|revisit|
        mmia-thesis|mmia-wait|hazard] [--budget 1]
        [--min-mi 0] [--seed 0] [--clip-index 0] [--connect ...]
    stare service attention ...

Reads:  ``keys.tracks(camera)`` (`StepTracks`), ``keys.belief_all(camera)``
        (`ActivityBelief`).
Writes: ``keys.attention(camera)`` (`AttentionDecision`, one per step).

On ``StepTracks(t)`` it decides from the newest belief of each track
(`stare.loop.handlers.AttentionHandler`). In lockstep every belief after ``t - 1`` is
published before the source emits ``StepTracks(t)``; as the beliefs and the tracks come
from different processes, the decision waits (at most ``--belief-wait`` s, 0: never) until
each track of step ``t`` that was also in step ``t - 1`` has its belief of ``t - 1``.
The random policy's seed is derived from ``--seed`` and ``--clip-index`` as
`stare.evaluation.annotations` does. A ``StepTracks`` with ``start`` starts a new stream
(`stare.loop.base.StepClock`, as in the parser). ``mmia-thesis`` ranks the thesis's MI
estimate, which the parser must compute (``--information thesis`` on the parser service).
"""

from __future__ import annotations

import logging
import sys
import time
from dataclasses import dataclass

from stare.loop.base import StepClock, seq_of, source_of
from stare.loop.simdetector import derived_seed
from stare.schemas import keys
from stare.schemas.messages import ActivityBelief, StepTracks
from stare.services.runtime.config import setting
from stare.services.runtime.shell import Service, ServiceConfig, config_or_exit, run_service

log = logging.getLogger("stare.services.attention")

NAME = "attention"
# = stare.attention.policies.KNOWN_POLICIES (tests/test_eval_zenoh.py checks it)
POLICIES = ("mmia", "mea", "all", "random", "round-robin", "revisit", "mmia-thesis",
            "mmia-wait", "hazard", "ahead", "hazard-revisit")


@dataclass(frozen=True, kw_only=True)
class AttentionConfig(ServiceConfig):
    policy: str = setting("mmia", "attention policy", choices=POLICIES)
    budget: int = setting(1, "tracks observed per step ('all' ignores it)", min=1,
                          max=100_000)
    min_mi: float = setting(0.0, "mmia/mea skip tracks whose MI is below X bits", min=0.0,
                            max=1000.0)
    phase_weight: float = setting(
        0.0, "mmia only: score MI + W x H x phase information (0: the thesis's MMIA)",
        min=0.0, max=100.0)
    seed: int = setting(0, "evaluation seed (random's is derived with --clip-index)", min=0,
                        max=2**32 - 1)
    clip_index: int = setting(0, "the clip's number, for the seed derivation", min=0)
    belief_wait: float = setting(
        2.0, "seconds to wait for the previous step's beliefs before deciding (0: never)",
        min=0.0, max=3600.0)


class AttentionShell:
    def __init__(self, svc: Service, config: AttentionConfig) -> None:
        self.svc = svc
        self.config = config
        self.handler = self._new_handler()
        self.previous: set[int] = set()  # the tracks of the last step seen
        self.belief_step: dict[int, int] = {}  # track -> step of its newest belief
        self.waiting: list[tuple[StepTracks, set[int], float]] = []
        self.last_step: int | None = None
        self.clock = StepClock()

    def _new_handler(self):
        from stare.attention.policies import make_policy
        from stare.loop.handlers import AttentionHandler

        c = self.config
        policy = make_policy(c.policy, seed=derived_seed(c.seed, c.clip_index, 1),
                             phase_weight=c.phase_weight if c.policy == "mmia" else 0.0)
        return AttentionHandler(policy, c.budget, c.min_mi, camera_id=c.camera)

    def on_tracks(self, msg: StepTracks) -> None:
        verdict = self.clock.take(msg.step, start=msg.start, final=msg.final,
                                  source=source_of(msg), seq=seq_of(msg))
        if verdict == "new":
            log.info("%s: a new stream at step %d", NAME, msg.step)
            self.handler = self._new_handler()
            self.previous, self.waiting = set(), []
            self.belief_step.clear()
        elif verdict != "ok":  # see stare.loop.base.StepClock
            self.svc.count(f"{verdict}_tracks")
            self.svc.refuse(keys.tracks(self.config.camera), msg, verdict,
                            f"the stream's newest step is {self.clock.newest}")
            return
        self.last_step = msg.step
        live = {t.track_id for t in msg.tracks}
        self.waiting.append((msg, live & self.previous, time.monotonic()))
        self.previous = live
        self.try_decide()

    def on_belief(self, msg: ActivityBelief) -> None:
        self.handler.on_belief(msg)
        if msg.step >= self.belief_step.get(msg.track_id, -1):
            self.belief_step[msg.track_id] = msg.step
        self.try_decide()

    def try_decide(self) -> None:
        now = time.monotonic()
        while self.waiting:
            msg, known, arrived = self.waiting[0]
            missing = [i for i in known if self.belief_step.get(i, -1) < msg.step - 1]
            late = now - arrived >= self.config.belief_wait
            if missing and not late and len(self.waiting) == 1:
                return
            if missing:
                self.svc.count("decided_without_beliefs")
                log.warning("%s: step %d decided without the step %d beliefs of tracks %s",
                            NAME, msg.step, msg.step - 1, sorted(missing))
            self.waiting.pop(0)
            self.handler.on_tracks(msg)
            self.svc.publish(keys.attention(self.config.camera), self.handler.decide(msg.step))


def setup(svc: Service) -> None:
    config: AttentionConfig = svc.config  # type: ignore[assignment]
    shell = AttentionShell(svc, config)
    svc.subscribe(keys.tracks(config.camera), shell.on_tracks)
    svc.subscribe(keys.belief_all(config.camera), shell.on_belief, ActivityBelief)
    svc.every(0.05, shell.try_decide)
    log.info("%s: policy %s, budget %d", NAME, config.policy, config.budget)


def main(config: AttentionConfig) -> int:
    from stare.services.annotations import with_instance

    return run_service(NAME, with_instance(config, NAME), setup)


if __name__ == "__main__":
    sys.exit(main(config_or_exit(AttentionConfig, prog="python -m stare.services.attention")))
