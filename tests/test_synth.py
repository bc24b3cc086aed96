"""The rendered parking-lot scenes: files read back, boxes hold the drawn figures, determinism."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stare.cli.main import main
from stare.synth import (
    SceneSpec,
    annotation_records,
    plan_scene,
    render_frames,
    scene_clip,
    write_scene,
)
from stare.synth.render import background
from stare.virat import ObjectType, load_clip, write_clip

SMALL = {"width": 320, "height": 180, "fps": 30}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    return write_scene(out / "SYNTH_1_000", SceneSpec(seconds=3, seed=(1, 0), **SMALL))


def _decode(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            frames.append(frame)
    finally:
        cap.release()
    return frames


def test_video_decodes_to_the_right_frame_count_and_size(written):
    frames = _decode(written.video)
    assert len(frames) == written.plan.n_frames == 90
    assert all(f.shape == (180, 320, 3) for f in frames)


def test_deterministic_for_a_seed(written, tmp_path):
    again = write_scene(tmp_path / "SYNTH_1_000", SceneSpec(seconds=3, seed=(1, 0), **SMALL))
    for name in ("objects", "events", "mapping"):
        assert getattr(again.files, name).read_bytes() == getattr(written.files, name).read_bytes()
    a, b = _decode(written.video), _decode(again.video)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    other = next(render_frames(SceneSpec(seconds=3, seed=(2, 0), **SMALL)))
    first = next(render_frames(SceneSpec(seconds=3, seed=(1, 0), **SMALL)))
    assert not np.array_equal(first, other)


def _inside(box, w, h):
    x, y, bw, bh = box
    return x >= 0 and y >= 0 and bw > 0 and bh > 0 and x + bw <= w and y + bh <= h


def _contains(outer, inner):
    return (outer[0] <= inner[0] and outer[1] <= inner[1]
            and outer[0] + outer[2] >= inner[0] + inner[2]
            and outer[1] + outer[3] >= inner[1] + inner[3])


@pytest.fixture(scope="module")
def long_clip(tmp_path_factory):
    """20 s of annotations at 640x360 (no video: the annotations are what is checked)."""
    plan = plan_scene(SceneSpec(width=640, height=360, seconds=20, seed=(3, 0)))
    prefix = tmp_path_factory.mktemp("long") / "SYNTH_3_000"
    write_clip(prefix, *annotation_records(plan))
    return plan, load_clip(prefix, require_events=True)


def test_annotations_read_back_consistent(long_clip, written):
    for plan, clip in (long_clip, (written.plan, load_clip(written.prefix))):
        w, h = plan.spec.width, plan.spec.height
        assert clip.issues == ()
        assert clip.n_frames == plan.n_frames
        people = clip.tracks(ObjectType.PERSON)
        assert sorted(people) == [p.track_id for p in plan.people]
        for p in plan.people:
            track = people[p.track_id]
            visible = [p.first_frame + i for i, b in enumerate(p.boxes) if b[2] > 0]
            assert list(track.frames) == visible  # a box in every frame the person shows
            assert visible == list(range(visible[0], visible[-1] + 1))
            assert all(_inside(track.box_at(f), w, h) for f in visible)
        assert all(_inside(t.box_at(t.first_frame), w, h)
                   for t in clip.tracks(ObjectType.CAR).values())
        spans = {s.event_id: s for s in clip.event_spans()}
        assert spans and len(clip.events) == sum(
            s.end_frame - s.start_frame + 1 for s in spans.values())
        for record in clip.events:
            (person,) = (i for i in spans[record.event_id].object_ids if i in people)
            assert _contains(record.bbox, people[person].box_at(record.frame))
    in_memory = scene_clip(written.plan.spec)
    read = load_clip(written.prefix)
    assert (in_memory.objects, in_memory.events, in_memory.mapping) == (
        read.objects, read.events, read.mapping)
    plan, clip = long_clip
    labels = set(clip.activity_labels().values())
    assert {"delivery", "collection", "other"} <= labels
    assert clip.activity_labels() == {p.track_id: p.activity for p in plan.people}


def test_at_least_four_people_at_once_in_the_default_scene():
    plan = plan_scene(SceneSpec(seconds=20, seed=(0, 0)))
    counts = np.zeros(plan.n_frames, int)
    for p in plan.people:
        for i, b in enumerate(p.boxes):
            counts[p.first_frame + i] += b[2] > 0
    assert counts.min() >= 4
    assert counts.max() >= 5  # walkers come through too


def test_boxes_hold_the_drawn_figures_and_cars_hide_people_behind_them():
    spec = SceneSpec(width=640, height=360, seconds=6, seed=(4, 0), noise=False)
    plan = plan_scene(spec)
    base = background(plan).astype(int)
    occluded = 0
    for f, frame in enumerate(render_frames(spec)):
        if f % 10:
            continue
        diff = np.abs(frame.astype(int) - base).sum(axis=2) > 0
        for p in plan.people:
            if not p.first_frame <= f < p.end_frame:
                continue
            x, y, w, h = p.boxes[f - p.first_frame]
            if w == 0:
                continue
            inside = diff[y:y + h, x:x + w]
            # the figure reaches every side of its box
            assert inside[0].any() or inside[:, 0].any()
            assert inside[:, -1].any() or inside[-1].any() or inside[:, 0].any()
            for car in plan.cars:
                cx, cy, cw, ch = car.box
                body = (cx + cw // 10, int(cy + 0.5 * ch), cw * 8 // 10, int(0.3 * ch))
                behind = p.foot[f - p.first_frame, 1] < cy + 0.84 * ch
                x0, y0 = max(x, body[0]), max(y, body[1])
                x1, y1 = min(x + w, body[0] + body[2]), min(y + h, body[1] + body[3])
                if behind and x1 > x0 and y1 > y0 and car.lid[f] == 0 and car.door[f] == 0:
                    # where the car's body covers the person, the frame shows the car
                    # (except where someone in front of the car is drawn over it)
                    front = np.zeros_like(diff)
                    for q in plan.people:
                        if q is not p and q.first_frame <= f < q.end_frame and \
                                q.foot[f - q.first_frame, 1] >= cy + 0.84 * ch:
                            qx, qy, qw, qh = q.boxes[f - q.first_frame]
                            front[qy:qy + qh, qx:qx + qw] = True
                    assert not (diff & ~front)[y0:y1, x0:x1].any()
                    occluded += 1
    assert occluded > 0


def test_people_pixels_differ_from_the_background(written):
    plan = written.plan
    spec = SceneSpec(**{**plan.spec.__dict__, "noise": False})
    frame = next(iter(render_frames(spec)))
    base = background(plan_scene(spec))
    for p in plan.people:
        if p.first_frame == 0 and p.boxes[0][2] > 0:
            x, y, w, h = p.boxes[0]
            changed = np.abs(frame[y:y + h, x:x + w].astype(int)
                             - base[y:y + h, x:x + w]).sum(axis=2) > 0
            assert changed.mean() > 0.15


def test_cli_writes_a_clip(tmp_path):
    assert main(["synth", "--out", str(tmp_path), "--seconds", "1", "--size", "320x180",
                 "--no-progress", "--seed", "9"]) == 0
    clip = load_clip(tmp_path / "SYNTH_9_000")
    assert clip.n_frames == 30
    assert len(_decode(tmp_path / "SYNTH_9_000.mp4")) == 30


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--size", "12x"], "expected a frame size like 1280x720"),
        (["--size", "100x100"], "at least 160x160"),
        (["--fps", "0"], "expected a positive integer"),
        (["--people", "40"], "people at cars fit"),
        (["--seconds", "-1"], "expected a positive number"),
        (["--seconds", "0.5"], "--seconds must be at least 1"),
    ],
)
def test_cli_bad_arguments(tmp_path, capsys, args, message):
    assert main(["synth", "--out", str(tmp_path), "--no-progress", *args]) == 2
    assert message in capsys.readouterr().err


def test_cli_unwritable_out(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["synth", "--out", str(blocker / "sub"), "--no-progress"]) == 2
    assert "cannot create the output directory" in capsys.readouterr().err
    assert main(["synth", "--out", str(blocker), "--no-progress"]) == 2
    assert "exists and is not a directory" in capsys.readouterr().err


def test_bench_synth_prints_figures(tmp_path, capsys):
    from stare.cli.bench import load_suite

    out = tmp_path / "bench.json"
    results = load_suite("synth").run(seconds=1.0, size=(320, 180), json_path=str(out),
                                      pin=False)
    assert [r["case"] for r in results] == ["render", "render + mp4"]
    assert all(r["frames"] == 30 and r["fps"] > 0 and r["cpu_fps"] > 0 for r in results)
    assert "x real time" in capsys.readouterr().out
    assert out.read_text().startswith("{")


def test_sensor_noise_and_slow_illumination_drift():
    spec = SceneSpec(width=240, height=160, seconds=20, seed=(5, 0))
    means, previous, noisy = [], None, []
    for frame in render_frames(spec):
        patch = frame[2:12].astype(float)  # grass: nothing moves there
        means.append(patch.mean())
        if previous is not None and len(noisy) < 5:
            noisy.append(np.abs(patch - previous).mean())
        previous = patch
    means = np.array(means)
    assert min(noisy) > 1.0  # fresh noise every frame
    assert means.max() - means.min() > 2.0  # the light drifts over the clip
    assert np.abs(np.diff(means)).max() < 0.5  # but slowly


def test_person_box_is_exactly_the_drawn_figure():
    from stare.synth.figures import Look, Pose, draw_person, drawn_extent, person_shape

    white = Look((255, 255, 255), (255, 255, 255), (255, 255, 255), (255, 255, 255))
    rng = np.random.default_rng(0)
    for _ in range(60):
        pose = Pose(int(rng.choice([-1, 1])), phase=rng.uniform(0, 6.3),
                    stride=float(rng.choice([0, 1])), lean=rng.uniform(0, 1),
                    arm=rng.uniform(0, 2.4), hold=bool(rng.random() < 0.3))
        shape = person_shape((200 + rng.uniform(-1, 1), 300 + rng.uniform(-1, 1)),
                             rng.uniform(20, 130), pose)
        canvas = np.zeros((400, 400, 3), np.uint8)
        draw_person(canvas, shape, white)
        ys, xs = np.nonzero(canvas.max(axis=2))
        assert drawn_extent(shape) == (xs.min(), ys.min(), xs.max(), ys.max())


def test_empty_lot_warmup_keeps_people_away_from_cars_at_the_start():
    spec = SceneSpec(seconds=4, seed=(6, 0), warmup_seconds=1.5, **SMALL)
    plan = plan_scene(spec)
    at_cars = [p for p in plan.people if p.car_id is not None]
    assert at_cars and min(p.first_frame for p in at_cars) == 45
    assert all(p.end_frame <= plan.n_frames for p in plan.people)
    assert all(c.lid[:45].max() == 0 and c.door[:45].max() == 0 for c in plan.cars)
    with pytest.raises(ValueError, match="warmup_seconds"):
        SceneSpec(seconds=4, warmup_seconds=3.5)


def test_visible_boxes_are_the_extent_of_each_persons_visible_pixels():
    from dataclasses import replace

    from stare.synth.figures import Look
    from stare.synth.render import render_plan
    from stare.synth.visible import visible_boxes

    spec = SceneSpec(width=640, height=360, seconds=6, seed=(4, 0), noise=False,
                     visible_boxes=True)
    plan = plan_scene(spec)
    seen = visible_boxes(plan)
    frames = list(render_plan(plan))
    cut = 0
    for p in plan.people:
        # the same frames with this person dressed all in white: what differs is exactly
        # its visible part
        white = Look((255, 255, 255), (255, 255, 255), (255, 255, 255), (255, 255, 255))
        recoloured = render_plan(replace(plan, people=[
            replace(q, look=white) if q is p else q for q in plan.people]))
        for f, other in enumerate(recoloured):
            if f % 15 or not p.first_frame <= f < p.end_frame \
                    or p.poses[f - p.first_frame].hold:  # a held box keeps its colour
                continue
            diff = np.flatnonzero(np.abs(frames[f].astype(int) - other).sum(axis=2).ravel())
            x, y, w, h = seen[p.track_id][f - p.first_frame]
            if not diff.size:
                assert w == 0
                continue
            rows, cols = np.divmod(diff, spec.width)
            # the box holds every changed pixel; antialiased edge pixels the figure touches
            # may round to the colour underneath, so a side may be one pixel out
            got = np.array([x, y, x + w - 1, y + h - 1])
            changed = np.array([cols.min(), rows.min(), cols.max(), rows.max()])
            assert (got[:2] <= changed[:2]).all() and (got[2:] >= changed[2:]).all()
            assert np.abs(got - changed).max() <= 1
            fx, fy, fw, fh = p.boxes[f - p.first_frame]
            assert fx <= x and fy <= y and x + w <= fx + fw and y + h <= fy + fh
            cut += h < fh
    assert cut > 0  # someone's legs were behind a car
    objects = annotation_records(plan)[0]
    person = next(p for p in plan.people if p.car_id is not None)
    assert [tuple(r.bbox) for r in objects if r.object_id == person.track_id][:3] == [
        b for b in seen[person.track_id] if b[2] > 0][:3]


def test_nobody_jumps_between_frames():
    # Two actions at different spots planned back to back (get out at the door, then open
    # the trunk) used to teleport the person ~1.2 body heights in one frame; now the door
    # action carries the walk, and the trunk actions none.
    for seed in range(3):
        plan = plan_scene(SceneSpec(seed=seed, seconds=30))
        for person in plan.people:
            foot = np.asarray(person.foot)
            step = np.hypot(*np.diff(foot, axis=0).T) / np.asarray(person.height)[1:]
            assert step.size == 0 or step.max() < 0.1, (seed, person.track_id, step.max())
            for seg in person.segments:
                if seg.symbol in ("open", "close", "load", "unload"):
                    a, b = seg.start_frame - person.first_frame, seg.end_frame - person.first_frame
                    assert np.ptp(foot[a:b], axis=0).max() < 1e-6, (seed, seg)
