"""The launcher's account of a run: what each consumer missed, from its own counts.

Every service reports, in its `ServiceStats`, the streams it lost messages of
(`stare.schemas.messages.StreamLoss`: gaps in the publishers' sequence numbers, a late
start, duplicates, messages it refused) and, in its last stats (``final``, sent as it
stops), the counts that prove the rest arrived. `loss_lines` turns the latest stats of
every process incarnation into report lines; `unproven` names the services whose last
incarnation sent no final counts, so that "nothing lost" is said only when every count
proves it.

`_RunReport` is the mix-in of `stare.services.launcher.run.Launcher` that says all this at the
end of a run, with the restarts, hangs and router outages the launcher saw.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping

from stare.schemas.messages import ServiceStats, StreamLoss

Incarnation = tuple[str, str, int]  # (service, instance, epoch)


def _clock(t_ns: int | None) -> str:
    if t_ns is None:
        return "?"
    return time.strftime("%H:%M:%S", time.gmtime(t_ns / 1e9)) + f".{t_ns // 10**8 % 10}"


def describe_loss(who: str, loss: StreamLoss) -> str:
    """One line: who lost what of which publisher's stream, when, up to which step."""
    parts = []
    if loss.missed:
        what = f"missed {loss.missed} message(s) in {loss.gaps} gap(s)"
        if loss.joined_at is not None:
            what += f" (the first it saw was seq {loss.joined_at})"
        parts.append(what)
    if loss.duplicates:
        parts.append(f"{loss.duplicates} duplicate(s)")
    if loss.refused:
        parts.append("refused " + ", ".join(f"{n} ({reason})" for reason, n in
                                            sorted(loss.refused.items())))
    when = f"noticed {_clock(loss.first_t_ns)}"
    if loss.last_t_ns != loss.first_t_ns:
        when += f" to {_clock(loss.last_t_ns)}"
    when += " UTC"
    if loss.step is not None:
        when += f", the last before step {loss.step}"
    return f"{who}: {'; '.join(parts)} of {loss.stream} from {loss.publisher}, {when}"


def loss_lines(stats: Mapping[Incarnation, ServiceStats]) -> list[str]:
    """A line per stream with losses in each incarnation's latest stats (restarted
    processes: ``(incarnation k)``), in service order."""
    lines = []
    by_name: dict[tuple[str, str], list[int]] = {}
    for service, instance, epoch in stats:
        by_name.setdefault((service, instance), []).append(epoch)
    for (service, instance), epochs in sorted(by_name.items()):
        epochs.sort()
        for k, epoch in enumerate(epochs):
            s = stats[(service, instance, epoch)]
            who = f"{service}/{instance}" + (f" (incarnation {k + 1})" if len(epochs) > 1
                                             else "")
            lines += [describe_loss(who, loss) for loss in s.losses]
            if s.loss_streams > len(s.losses):
                lines.append(f"{who}: and {s.loss_streams - len(s.losses)} more stream(s) "
                             "with losses")
    return lines


def unproven(stats: Mapping[Incarnation, ServiceStats],
             names: Iterable[tuple[str, str]]) -> list[tuple[str, str]]:
    """The (service, instance) of ``names`` whose newest incarnation sent no final stats
    (or none at all): what they received is not proven."""
    newest: dict[tuple[str, str], ServiceStats] = {}
    for (service, instance, _epoch), s in sorted(stats.items(), key=lambda kv: kv[0]):
        newest[(service, instance)] = s
    return sorted(n for n in set(names) if n not in newest or not newest[n].final)


def _newest(stats: Mapping[Incarnation, ServiceStats]) -> dict[str, ServiceStats]:
    """``service/instance`` -> the stats of its newest incarnation."""
    out: dict[str, ServiceStats] = {}
    for (service, instance, _epoch), s in sorted(stats.items(), key=lambda kv: kv[0]):
        out[f"{service}/{instance}"] = s
    return out


def tail_lines(stats: Mapping[Incarnation, ServiceStats],
               finished: Iterable[tuple[str, str]] = ()) -> list[str]:
    """What never reached a consumer at the end of a stream (no later message showed it
    as a gap): for the newest incarnation of every consumer and of every publisher, each
    stream the publisher sent on that the consumer subscribes to, against how far the
    consumer got in it (`ServiceStats.sent`, ``seen``, ``subscribed``). Consumers in
    ``finished`` (service, instance) ended by themselves (exit 0: their input was done)
    and are not expected to have received what came after."""
    from stare.services.pipeline import keys_intersect

    newest = _newest(stats)
    done = {f"{service}/{instance}" for service, instance in finished}
    lines = []
    for who, consumer in sorted(newest.items()):
        if who in done:
            continue
        seen = {(x.stream, x.publisher): x for x in consumer.seen}
        for publisher, sender in sorted(newest.items()):
            if publisher == who or sender.origin is None:
                continue
            for stream, n in sorted(sender.sent.items()):
                if not any(keys_intersect(sub, stream) for sub in consumer.subscribed):
                    continue
                got = seen.get((stream, publisher))
                if got is None or got.epoch < sender.origin.epoch:
                    lines.append(f"{who}: received none of the {n} message(s) of {stream} "
                                 f"from {publisher}")
                elif got.epoch == sender.origin.epoch and got.next_seq < n:
                    lines.append(f"{who}: never received the last {n - got.next_seq} of "
                                 f"{n} message(s) of {stream} from {publisher}")
    return lines


def recorded_lines(stats: Mapping[Incarnation, ServiceStats]) -> list[str]:
    """Per recorder (its newest incarnation, when its final counts came: otherwise the
    report's lines read back from its files say it), what it received of each stream it
    records against what the publishers sent (`ServiceStats.sent`, newest incarnations):
    ``stream got of sent``, summed over publishers. Received is one past the last ``seq`` less the
    numbers it missed (`Ledger`: exact, late arrivals included)."""
    from stare.services.pipeline import keys_intersect

    newest = _newest(stats)
    lines = []
    for who, rec in sorted(newest.items()):
        if rec.service != "recorder" or not rec.final:  # no final counts: read back instead
            continue
        seen = {(x.stream, x.publisher): x for x in rec.seen}
        missed = {(x.stream, x.publisher): x.missed for x in rec.losses}
        totals: dict[str, list[int]] = {}
        for publisher, sender in sorted(newest.items()):
            if publisher == who or sender.origin is None:
                continue
            for stream, n in sender.sent.items():
                if not any(keys_intersect(sub, stream) for sub in rec.subscribed):
                    continue
                got = seen.get((stream, publisher))
                k = 0
                if got is not None and got.epoch == sender.origin.epoch:
                    k = min(n, got.next_seq) - missed.get((stream, publisher), 0)
                total = totals.setdefault(stream, [0, 0])
                total[0] += max(0, k)
                total[1] += n
        if totals:
            lines.append(f"{who}: " + ", ".join(f"{stream} {got} of {n}" for stream, (got, n)
                                                 in sorted(totals.items())))
    return lines


def dropped_lines(stats: Mapping[Incarnation, ServiceStats]) -> tuple[list[str], list[str]]:
    """Messages that reached a service but were never handled, per incarnation: (those a
    full reliable queue refused: lost; those its droppable queues dropped by design, the
    oldest first, payloads that did not decode and messages without an `Origin`, which
    cannot be checked: noted, not counted as lost)."""
    lost, noted = [], []
    for (service, instance, _epoch), s in sorted(stats.items(), key=lambda kv: kv[0]):
        who = f"{service}/{instance}"
        # the recorder's own queues are in `stare.services.launcher.watch.recording_losses`
        queues = service != "recorder"
        overflow = int(s.extra.get("overflow", 0)) if queues else 0
        if overflow:
            lost.append(f"{who}: {overflow} message(s) refused by a full reliable queue "
                        "(overflow): never handled")
        kinds = ", ".join(f"{name.removeprefix('dropped_')} {int(n)}"
                          for name, n in sorted(s.extra.items())
                          if name.startswith("dropped_") and n)
        if kinds and queues:
            noted.append(f"{who}: dropped the oldest of its droppable queues by design "
                         f"({kinds}): never handled")
        if s.decode_errors:
            noted.append(f"{who}: {s.decode_errors} payload(s) that did not decode, dropped")
        if s.unsequenced:
            noted.append(f"{who}: {s.unsequenced} message(s) without a sequence number (not "
                         "sent by a stare service): not checked")
    return lost, noted


def counts(progress, pids: Mapping[str, int], finished: Iterable[str] = (),
           recordings: Mapping[str, str] = {}, since_ns: int = 0
           ) -> tuple[list[str], list[str], int, list]:
    """From the launcher's watch (`stare.services.launcher.watch.Progress`) once every
    node was stopped, node id -> the pid of its last process, the nodes that exited 0
    by themselves, and recorder node id -> its output directory: (lines of counted
    losses, lines of what is noted or not known, which rule out "nothing lost" but not
    the exit status, messages checked, re-initialised tracks). A recorder whose final
    counts never came is accounted from its files instead
    (`stare.services.launcher.readback`)."""
    from stare.services.launcher.readback import readback_lines
    from stare.services.launcher.watch import recording_losses

    names = {}
    for node, pid in pids.items():
        beat = progress.beat(pid)
        if beat is not None:
            names[node] = (beat.service, beat.instance)
    progress.wait_final(set(names.values()))
    progress.settle()  # the final step's TrackEnded may still be in flight
    stats = progress.stats
    ended = [names[node] for node in finished if node in names]
    dropped, noted = dropped_lines(stats)
    counted = [*loss_lines(stats), *tail_lines(stats, ended), *dropped,
               *recording_losses(progress.recorder_stats.values())]
    missing = set(unproven(stats, names.values()))
    for node, out in recordings.items():
        if names.get(node) in missing:
            who = "/".join(names[node])
            counted = [line for line in counted if not line.startswith((f"{who}:",
                                                                        f"{who} ("))]
            counted += readback_lines(who, out, stats, since_ns)
            missing.discard(names[node])
    unknown = noted + [f"{node}: no final counts (it did not stop cleanly): what it missed "
                       "is not known" for node, name in names.items() if name in missing]
    return counted, unknown, checked_total(stats), progress.reinitialised_tracks()


def checked_total(stats: Mapping[Incarnation, ServiceStats]) -> int:
    """Messages checked against their sequence numbers, over every incarnation."""
    return sum(s.sequenced for s in stats.values())


class _RunReport:
    """The end-of-run report and summary of `stare.services.launcher.run.Launcher` (a mix-in:
    the nodes, the watch and the outages are the launcher's)."""

    def _report(self) -> bool:
        """What was lost (restarts, hangs, router outages, every consumer's counts of
        missed, doubled and refused messages, re-initialised tracks); True if anything
        counted was lost. "nothing lost" only when every node's final counts prove it."""
        lost = []
        for name, run in self.nodes.items():
            if run.restarts or run.exits:
                lost.append(f"{name}: {len(run.exits)} exit(s) {run.exits}"
                            + (f", {run.hangs} hang(s)" if run.hangs else "")
                            + f", {run.restarts} restart(s): its in-memory state was lost")
        if self.outages:
            lost.append(f"router: {len(self.outages)} restart(s), outage "
                        + ", ".join(f"{o:.1f} s" for o in self.outages)
                        + ": messages published meanwhile were lost")
        silences = self.silence.spans(time.monotonic())
        if silences:
            lost.append(f"router unreachable (no heartbeat from any node) {len(silences)} "
                        "time(s), " + ", ".join(f"{o:.1f} s" for o in silences)
                        + ": what it cost is in the counts below")
        if self.progress is None:
            counted, unknown, checked = [], ["no watch of the router: nothing was counted"], 0
        else:
            pids = {n: r.proc.pid for n, r in self.nodes.items() if r.proc is not None}
            finished = [n for n, r in self.nodes.items() if r.done]
            outs = {n.id: n.parameters["out"] for n in self.pipeline.nodes
                    if n.service == "recorder" and n.parameters.get("out")}
            counted, unknown, checked, tracks = counts(self.progress, pids, finished, outs,
                                                       self._started_ns)
            if tracks:
                ids = ", ".join(f"{c}/{t}" for c, t in tracks)
                lost.append(f"tracks re-initialised (parser state lost, beliefs restarted "
                            f"mid-track, or steps that never reached the parser: their "
                            f"beliefs are not a clean run's): {len(tracks)}: {ids}")
            unknown += [f"{node}: never sent a heartbeat: what it missed is not known"
                        for node in self.nodes if node not in pids
                        or self.progress.beat(pids[node]) is None]
        if not (lost or counted or unknown):
            self.say("launcher", f"report: nothing lost ({checked} messages checked against "
                                 "their publishers' sequence numbers)")
            return False
        for line in [*lost, *counted, *unknown]:
            self.say("launcher", f"report: {line}")
        return bool(counted)

    def _summary(self) -> None:
        """What was recognised per track, and where the run's outputs are."""
        from stare.services.launcher.watch import summary_lines

        if self.progress is not None:  # settled by `_report`
            for line in summary_lines(self.progress.ended.values()):
                self.say("launcher", f"summary: {line}")
        for node in self.pipeline.nodes:
            if node.service == "recorder" and node.parameters.get("out"):
                self.say("launcher", f"recording: {node.parameters['out']} (stare recording "
                                     "info | stare replay | stare view)")
        if self.progress is not None:
            for line in recorded_lines(self.progress.stats):
                self.say("launcher", f"recorded (received of sent): {line}")
            if node.service == "viewer" and node.parameters.get("save"):
                self.say("launcher", f"rerun view: {node.parameters['save']} (rerun FILE)")

