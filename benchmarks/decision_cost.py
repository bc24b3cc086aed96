"""Decision cost of each attention policy, printed by ``stare bench loop``.

The cost of one decision in the attention service, without the transport: an
`stare.loop.handlers.AttentionHandler` holding one ``ActivityBelief`` message per track (3
grammars, 7 terminals, numbers drawn once from a fixed seed) decides step after step
(``on_tracks`` then ``decide``: the candidates from the messages, the policy's choice, the
decision message). Per policy and track count: the median wall time of a decision over
``repeats`` steps, and its ratio to mmia's measured in the same run. Policies alternate step
by step, so a burst of load on the machine falls on all of them alike.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence

import numpy as np

__all__ = ["decision_costs", "format_decisions"]

POLICIES = ("mmia", "hazard-revisit", "ahead", "hazard", "revisit", "mmia-wait", "round-robin",
            "random")


def _messages(n: int, rng: np.random.Generator):
    from stare.schemas.messages import ActivityBelief, TrackBox

    grammars, terminals = ["collection", "delivery", "other"], [
        "load", "unload", "open", "close", "getin", "getout", "wander"]
    beliefs = []
    for track_id in range(n):
        post = rng.dirichlet(np.ones(3))
        nxt = rng.dirichlet(np.ones(7))
        h = float(-(post * np.log2(post)).sum())
        mi = float(rng.uniform(0, h))
        beliefs.append(ActivityBelief(
            camera_id="bench", step=0, track_id=track_id, t_ns=0, grammars=grammars,
            posterior=post.tolist(), prefix_log_likelihood=[-1.0, -2.0, -3.0],
            entropy_bits=h, expected_entropy_bits=h - mi, mutual_information_bits=mi,
            terminals=terminals, next_symbol=nxt.tolist(), observed=False))
    boxes = [TrackBox(track_id=i, bbox_xywh_px=(0.0, 0.0, 10.0, 20.0)) for i in range(n)]
    return beliefs, boxes


def decision_costs(tracks: Sequence[int], repeats: int = 60,
                   policies: Sequence[str] = POLICIES) -> list[dict]:
    """Per track count: median µs per decision for each policy and the ratio to mmia."""
    from stare.loop.handlers import AttentionHandler
    from stare.schemas.messages import StepTracks

    out = []
    for n in tracks:
        beliefs, boxes = _messages(n, np.random.default_rng(n))
        handlers = {p: AttentionHandler(p, 1, camera_id="bench", clock=lambda: 0)
                    for p in policies}
        for handler in handlers.values():
            for msg in beliefs:
                handler.on_belief(msg)
        times: dict[str, list[float]] = {p: [] for p in policies}
        for step in range(repeats):
            msg = StepTracks(camera_id="bench", step=step, t_ns=0, frame_start=step * 15,
                             frame_end=step * 15 + 15, tracks=boxes)
            for p, handler in handlers.items():
                started = time.perf_counter()
                handler.on_tracks(msg)
                handler.decide(step)
                times[p].append(time.perf_counter() - started)
        medians = {p: statistics.median(t) * 1e6 for p, t in times.items()}
        out.append({"tracks": n, "median_us": medians,
                    "ratio_to_mmia": {p: medians[p] / medians["mmia"] for p in policies}})
    return out


def format_decisions(rows: list[dict]) -> str:
    """The decision-cost table (markdown, like the loop's)."""
    if not rows:
        return ""
    policies = list(rows[0]["median_us"])
    lines = ["", "| tracks | " + " | ".join(f"{p} µs (x mmia)" for p in policies) + " |",
             "|---|" + "---|" * len(policies)]
    for row in rows:
        cells = [f"{row['median_us'][p]:,.0f} ({row['ratio_to_mmia'][p]:.2f})"
                 for p in policies]
        lines.append(f"| {row['tracks']} | " + " | ".join(cells) + " |")
    lines.append("decision cost: AttentionHandler on_tracks + decide from one belief message "
                 "per track, median over the steps, policies interleaved")
    return "\n".join(lines) + "\n"
