"""The front-end benchmark's table (`benchmarks.bench_frontend.format_table`): ratios to
the decode-only rate and the CPUs the paced front end needs for 80 % of it."""

from __future__ import annotations

from benchmarks.bench_frontend import CASES, PACED_FRAME_QUEUE, format_table


def _report() -> dict:
    full = {"frames": 120, "previews": 60, "frames_sent": 40, "tracker_received": 60,
            "tracked": 60, "eptz_received": 40, "crops": 30, "bytes_vs_all_tracks": 0.1,
            "bytes_vs_full_frame": 0.001, "ingest_cpu_ms": 3.0, "tracker_cpu_ms": 8.0,
            "attention_cpu_ms": 0.5, "eptz_cpu_ms": 1.0}
    median = {"decode": {"fps": 500.0, "frames": 120, "decode_cpu_ms": 2.0},
              "decode/1": {"fps": 450.0, "frames": 120, "decode_cpu_ms": 1.6},
              "ingest": {"fps": 400.0, "frames": 120, "ingest_cpu_ms": 3.0,
                         "previews": 120, "frames_sent": 0},
              "tracker_stages": {"previews": 64, "update_ms": 12.0, "blobs_ms": 5.0,
                                 "persons_ms": 4.5, "rest_ms": 2.5}}
    for case in CASES[3:]:
        median[case] = {**full, "fps": 100.0}
    for case in CASES[1:]:
        median[case]["ratio"] = median[case]["fps"] / 500.0
    return {"machine": {"cpus": 2}, "size": [1280, 720], "frames": 120, "repeat": 1,
            "median": median}


def test_ratios_and_the_cpus_a_paced_front_end_needs():
    table = format_table(_report()).splitlines()
    lines = {line.split()[0]: line for line in table[2:-1]}
    assert list(lines) == list(CASES)
    assert lines["decode/1"].split()[1:4] == ["450.0", "0.90", "1.6"]
    assert lines["ingest"].split()[1:4] == ["400.0", "0.80", "3.0"]
    assert lines["paced/2"].split()[1:4] == ["100.0", "0.20", "12.5"]
    # 12.5 CPU ms per frame x 0.8 x 500 fps = 5 CPUs
    assert lines["paced/2"].endswith("CPUs for 0.8: 5.00")
    assert "CPUs for" not in lines["frontend/2"]
    assert "tracked 100%" in lines["frontend/2"]
    assert table[-1].endswith("12.0 CPU ms per preview = blob maps 5.0 + person windows "
                              "4.5 + tracks and looks 2.5")


def test_the_paced_cropper_queue_holds_the_frames_in_flight():
    # max-ahead 2 + the step being cropped + the step awaiting its decision, every 3rd frame
    assert PACED_FRAME_QUEUE >= 4 * 15 // 3


def test_the_real_footage_table_prints_each_part_and_the_cameras_per_core():
    from benchmarks.frontend_real import PARTS
    from benchmarks.frontend_real import format_table as real_table

    row = {"size": "768x576", "fps": 10, "every": 2, "scale": 0.5, "foreground": "det",
           "engine": "openvino", "fg_scale": 0.5,
           "decode_ms": 1.0, "preview_ms": 2.0, "blobs_ms": 5.0,
           "forward_ms": 36.0, "tiles_ms": 4.0, "tracks_ms": 2.0,
           "total_ms": 50.0, "cameras_per_core": 2.0}
    line = real_table([row]).splitlines()[-1].split()
    assert line[:8] == ["768x576", "10", "2", "5.0", "0.50", "det", "openvino", "0.50"]
    assert line[8:8 + len(PARTS)] == ["1.0", "2.0", "5.0", "36.0", "4.0", "2.0"]
    assert line[-2:] == ["50.0", "2.00"]
