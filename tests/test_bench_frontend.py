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
              "ingest": {"fps": 400.0, "frames": 120, "ingest_cpu_ms": 3.0,
                         "previews": 120, "frames_sent": 0}}
    for case in CASES[2:]:
        median[case] = {**full, "fps": 100.0}
    for case in CASES[1:]:
        median[case]["ratio"] = median[case]["fps"] / 500.0
    return {"machine": {"cpus": 2}, "size": [1280, 720], "frames": 120, "repeat": 1,
            "median": median}


def test_ratios_and_the_cpus_a_paced_front_end_needs():
    lines = {line.split()[0]: line for line in format_table(_report()).splitlines()[2:]}
    assert list(lines) == list(CASES)
    assert lines["ingest"].split()[1:4] == ["400.0", "0.80", "3.0"]
    assert lines["paced/2"].split()[1:4] == ["100.0", "0.20", "12.5"]
    # 12.5 CPU ms per frame x 0.8 x 500 fps = 5 CPUs
    assert lines["paced/2"].endswith("CPUs for 0.8: 5.00")
    assert "CPUs for" not in lines["frontend/2"]
    assert "tracked 100%" in lines["frontend/2"]


def test_the_paced_cropper_queue_holds_the_frames_in_flight():
    # max-ahead 2 + the step being cropped + the step awaiting its decision, every 3rd frame
    assert PACED_FRAME_QUEUE >= 4 * 15 // 3
