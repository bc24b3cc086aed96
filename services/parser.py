"""The parser: one shard of the tracks' activity beliefs (`stare.loop.handlers.ParserHandler`).

::

    python -m stare.services.parser --grammars DIR [--shard I/N] [--prune 1e-12]
        [--max-states N] [--group-prune X] [--confusion detector|identity]
        [--observation soft|report] [--information exact|thesis]
        [--connect ...]
    stare service parser ...

Reads:  ``keys.tracks(camera)`` (`StepTracks`), ``keys.attention(camera)``
        (`AttentionDecision`), ``keys.actions_all(camera)`` (`ActionLikelihoods`).
Writes: ``keys.belief(camera, track)`` (`ActivityBelief`), ``keys.track_ended(camera)``
        (`TrackEnded`), ``keys.beliefs_done(camera)`` (`BeliefsDone`, one per step).

When a step is finished: step ``t`` is finished (``finish_step(t)``) once its
``StepTracks`` and its ``AttentionDecision`` are in and the detector has answered every
chosen track this shard owns (shard ``I`` of ``N`` owns ``track_id % N == I``), or
``--step-timeout`` s after its ``StepTracks`` arrived (logged, counted in
``step_timeouts``: the step is finished with the missing observations missing). Steps
are finished in order; a later step that is ready finishes the earlier ones first.
A ``StepTracks`` with ``start`` starts a new stream (fresh beliefs); nothing else does
(a step 0 without it, even after the final step, is no restart). A step more than 64
past or behind the newest one, or from another source than the stream's without
``start``, is refused, counted
(``future_tracks``, ``behind_tracks``, ``foreign_tracks``, and per publisher in the
stats' losses) and logged (`stare.loop.base.StepClock`): one forged message must not
make every later step look late nor wipe the beliefs; a step at or before the last
finished one is counted in ``late_tracks`` and logged. A far step of the stream's own
source whose sequence number moved as far is taken (the parser is back from a stall past
the lease); steps that never came are counted in ``skipped_steps``, and the tracks the
parser knew are stepped over them without observations and marked ``reinitialised``
(`stare.loop.parser.ParserHandler`), so the report names every track whose belief they
touched.

``--confusion detector`` (default) models the simulated detector's substitutions with
``--substitution-rate`` in the beliefs' predictions, as ``stare eval`` does;
``--confusion-file`` takes a trained detector's measured matrix instead.
``--observation report`` steps the beliefs with the confusion row of each output's top
symbol, the update the attention's MI assumes (`stare.belief.ActivityBelief`).
"""

from __future__ import annotations

import logging
import sys
import time
from dataclasses import dataclass

from stare.loop.base import StepClock, seq_of, source_of
from stare.schemas import keys
from stare.schemas.messages import (
    ActionLikelihoods,
    ActivityBelief,
    AttentionDecision,
    BeliefsDone,
    StepTracks,
    TrackEnded,
)
from stare.services.runtime.config import setting
from stare.services.runtime.shell import Service, ServiceConfig, config_or_exit, run_service

log = logging.getLogger("stare.services.parser")

NAME = "parser"


@dataclass(frozen=True, kw_only=True)
class ParserConfig(ServiceConfig):
    grammars: str | None = setting(None, "directory of activity grammars (*.scfg)")
    shard: str = setting("0/1", "this shard I of N shards (I/N)", pattern=r"[0-9]+/[1-9][0-9]*")
    prune: float = setting(1e-12, "beam: drop states below X times the best", min=0.0,
                           max=0.999999)
    max_states: int | None = setting(None, "cap on origins per dotted rule and column", min=1)
    group_prune: float = setting(0.0, "beam: also drop states below X times their own dotted "
                                      "rule's best (0: off)", min=0.0, max=0.999999)
    merge_origins: bool = setting(False, "merge the origins of a dotted rule whose futures are "
                                         "proportional: exact, faster on long tracks, slower "
                                         "on the loop's short ones (default off)")
    confusion: str = setting("detector", "detector model in the predictions",
                             choices=("detector", "identity"))
    substitution_rate: float = setting(0.2, "the detector's substitution rate (--confusion "
                                            "detector)", min=0.0, max=1.0)
    confusion_file: str | None = setting(
        None, "a measured confusion matrix C[r, q] = P(report r | true q) as CSV, e.g. a "
              "trained model's confusion.csv (models/NAME/); overrides --confusion")
    observation: str = setting(
        "soft", "how detector outputs update the beliefs: soft (as likelihoods, the thesis) "
                "or report (the top score as a report, its confusion row as the likelihood)",
        choices=("soft", "report"))
    information: str = setting(
        "exact", "the beliefs' expected entropy and MI: exact, or the thesis's estimate "
                 "(what --policy mmia-thesis ranks by)", choices=("exact", "thesis"))
    viterbi: bool = setting(True, "Viterbi parse of each ended track")
    step_timeout: float = setting(
        5.0, "seconds after a step's tracks to finish it without the missing observations "
             "(below the source's --step-timeout)",
        min=0.01, max=3600.0)

    def __post_init__(self) -> None:
        if not self.grammars:
            raise ValueError("--grammars is required (a directory of *.scfg files)")
        index, n = (int(v) for v in self.shard.split("/"))
        if index >= n:
            raise ValueError(f"--shard {self.shard}: I must be below N")

    @property
    def shard_index(self) -> tuple[int, int]:
        index, n = (int(v) for v in self.shard.split("/"))
        return index, n


class ParserShell:
    """Decides when each step is finished (see the module docstring) and publishes."""

    def __init__(self, svc: Service, config: ParserConfig) -> None:
        from stare.loop.inputs import load_grammars
        from stare.loop.simdetector import detector_confusion
        from stare.virat import TERMINALS

        self.svc = svc
        self.config = config
        self.compiled = load_grammars(config.grammars or "", TERMINALS)
        self.alphabet = self.compiled[0].alphabet
        if config.confusion_file:
            from stare.parsing.observations import read_confusion

            self.confusion = read_confusion(config.confusion_file, self.alphabet)
        else:
            self.confusion = (detector_confusion(self.alphabet, config.substitution_rate)
                              if config.confusion == "detector" else None)
        self.shard, self.n_shards = config.shard_index
        self.handler = self._new_handler()
        self._reset()

    def _new_handler(self):
        from stare.loop.handlers import ParserHandler

        c = self.config
        return ParserHandler(self.compiled, self.alphabet, c.camera, self.shard, self.n_shards,
                             prune=c.prune, max_states=c.max_states,
                             group_prune=c.group_prune, merge_origins=c.merge_origins,
                             confusion=self.confusion,
                             observation=c.observation, viterbi=c.viterbi,
                             information=c.information)

    def _reset(self) -> None:
        self.tracks: dict[int, tuple[StepTracks, float]] = {}  # step -> (msg, arrival)
        self.wanted: dict[int, set[int]] = {}  # step -> chosen ids owned here
        self.got: dict[int, set[int]] = {}  # step -> ids with an observation
        self.finished: int | None = None
        self.clock = StepClock()

    def owns(self, track_id: int) -> bool:
        return self.handler.owns(track_id)

    def on_tracks(self, msg: StepTracks) -> None:
        verdict = self.clock.take(msg.step, start=msg.start, final=msg.final,
                                  source=source_of(msg), seq=seq_of(msg))
        if verdict == "new":
            log.info("%s: a new stream at step %d, fresh beliefs", NAME, msg.step)
            self.handler = self._new_handler()
            self.tracks.clear()  # the decisions and observations that came are the new ones
            self.finished = None
        elif verdict != "ok":  # see stare.loop.base.StepClock
            self.svc.count(f"{verdict}_tracks")
            self.svc.refuse(keys.tracks(self.config.camera), msg, verdict,
                            f"the stream's newest step is {self.clock.newest}")
            return
        if self.finished is not None and msg.step <= self.finished:
            self.svc.count("late_tracks")
            log.warning("%s: dropped the tracks of step %d: step %d is already finished",
                        NAME, msg.step, self.finished)
            return
        skipped = self.handler.skipped_steps
        self.handler.on_tracks(msg)
        if self.handler.skipped_steps > skipped:
            step, missed, tracks = self.handler.last_gap
            self.svc.count("skipped_steps", missed)
            log.warning("%s: steps %d..%d never came (a gap in the tracks stream, a stall "
                        "past the lease): tracks %s stepped over them without observations "
                        "and marked re-initialised", NAME, step - missed, step - 1, tracks)
        self.tracks[msg.step] = (msg, time.monotonic())
        self.try_finish()

    def on_decision(self, msg: AttentionDecision) -> None:
        self.wanted[msg.step] = {i for i in msg.chosen_track_ids if self.owns(i)}
        self.try_finish()

    def on_actions(self, msg: ActionLikelihoods) -> None:
        self.handler.on_actions(msg)
        if self.owns(msg.track_id):
            self.got.setdefault(msg.step, set()).add(msg.track_id)
        self.try_finish()

    def _ready(self, step: int) -> bool:
        if step not in self.wanted:
            return False
        live = {t.track_id for t in self.tracks[step][0].tracks}
        return (self.wanted[step] & live) <= self.got.get(step, set())

    def try_finish(self) -> None:
        """Finish every step that is ready, timed out, or earlier than a ready one."""
        now = time.monotonic()
        pending = sorted(self.tracks)
        ready = [s for s in pending if self._ready(s)]
        last_ready = ready[-1] if ready else -1
        for step in pending:
            if step <= last_ready or self._ready(step):
                self._finish(step)
            elif now - self.tracks[step][1] > self.config.step_timeout:
                self.svc.count("step_timeouts")
                log.warning("%s: step %d: no answer of the detector within %g s; finishing "
                            "it with %d observation(s) missing", NAME, step,
                            self.config.step_timeout,
                            len(self.wanted.get(step, set()) - self.got.get(step, set())))
                self._finish(step)
            else:
                break

    def _finish(self, step: int) -> None:
        self.tracks.pop(step)
        self.wanted.pop(step, None)
        self.got.pop(step, None)
        for old in [s for s in self.got if s < step]:
            del self.got[old]
        for old in [s for s in self.wanted if s < step]:
            del self.wanted[old]
        camera = self.config.camera
        for msg in self.handler.finish_step(step):
            if isinstance(msg, ActivityBelief):
                self.svc.publish(keys.belief(camera, msg.track_id), msg)
            elif isinstance(msg, TrackEnded):
                self.svc.publish(keys.track_ended(camera), msg)
            elif isinstance(msg, BeliefsDone):
                self.svc.publish(keys.beliefs_done(camera), msg)
        self.finished = step
        self.svc.progress(step)


def setup(svc: Service) -> None:
    config: ParserConfig = svc.config  # type: ignore[assignment]
    shell = ParserShell(svc, config)
    svc.subscribe(keys.tracks(config.camera), shell.on_tracks)
    svc.subscribe(keys.attention(config.camera), shell.on_decision)
    svc.subscribe(keys.actions_all(config.camera), shell.on_actions, ActionLikelihoods)
    svc.every(0.05, shell.try_finish)
    log.info("%s: shard %d/%d, grammars %s", NAME, shell.shard, shell.n_shards,
             ", ".join(shell.handler.grammar_names))


def main(config: ParserConfig) -> int:
    from stare.services.annotations import with_instance

    try:
        return run_service(NAME, with_instance(config, NAME, str(config.shard_index[0])),
                           setup)
    except (OSError, ValueError) as exc:  # unreadable or bad grammars
        log.error("%s: %s", NAME, exc)
        return 2


if __name__ == "__main__":
    sys.exit(main(config_or_exit(ParserConfig, prog="python -m stare.services.parser")))
