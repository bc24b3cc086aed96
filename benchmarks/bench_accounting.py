"""``stare bench accounting``: what the end-to-end accounting adds per message.

This prints figures; it is not a test and asserts nothing about speed.

In one process, on the messages the loop sends most (`StepTracks` of 10 people, an
`ActivityBelief` of 3 grammars, a 10 KB jpeg crop), per message and as medians over
``--repeat`` runs of ``messages`` each (default 3 runs of 20,000; ``--quick`` 1 of 2,000):

* send: `codec.encode` alone, against the `Origin` stamp (`Stamper.stamp` and
  ``msgspec.structs.force_setattr``, what `Service.publish` adds) plus the encode;
* receive: `codec.decode` alone, against the decode plus `keys.stream` and
  `Ledger.check` (what every subscription adds);
* the bytes the header adds on the wire.

Ratios are of figures measured in the same run, side by side.
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import msgspec


def _messages():
    from stare.schemas.messages import ActivityBelief, Image, StepTracks, TrackBox

    tracks = StepTracks(camera_id="cam0", step=7, t_ns=time.time_ns(), frame_start=105,
                        frame_end=120, tracks=[TrackBox(track_id=100 + j,
                                                        bbox_xywh_px=(10.0 * j, 5.0, 40.0, 90.0))
                                               for j in range(10)])
    belief = ActivityBelief(camera_id="cam0", step=7, track_id=101, t_ns=time.time_ns(),
                            grammars=["collection", "delivery", "other"],
                            posterior=[0.2, 0.5, 0.3], prefix_log_likelihood=[-3.0, -2.0, -2.5],
                            entropy_bits=1.4, expected_entropy_bits=1.1,
                            mutual_information_bits=0.3, terminals=list("abcdefg"),
                            next_symbol=[0.1] * 7, observed=True)
    crop = Image(camera_id="cam0", step=7, t_ns=time.time_ns(), frame_index=105,
                 region_xywh_px=(0.0, 0.0, 128.0, 128.0), width_px=128, height_px=128,
                 encoding="jpeg", data=bytes(10_000), track_id=101, zoom=1.0)
    return {"tracks": ("stare/cam0/tracks", tracks),
            "belief": ("stare/cam0/belief/101", belief),
            "crop": ("stare/cam0/crops/101", crop)}


def _time(fn, n: int) -> float:
    """Microseconds per call of ``fn(i)`` over ``n`` calls."""
    start = time.perf_counter()
    for i in range(n):
        fn(i)
    return (time.perf_counter() - start) / n * 1e6


def measure(key: str, msg, n: int) -> dict[str, float]:
    from stare.schemas import codec, keys
    from stare.services.runtime.accounting import Ledger, Stamper

    stamper = Stamper("bench/bench")
    stream = keys.stream(key)
    msgspec.structs.force_setattr(msg, "origin", None)  # as built, before any publish
    plain = codec.encode(msg)

    def stamped_encode(_i: int) -> bytes:
        msgspec.structs.force_setattr(msg, "origin", stamper.stamp(stream))
        return codec.encode(msg)

    payloads = [stamped_encode(i) for i in range(n)]
    type_ = type(msg)
    ledger = Ledger()

    def checked_decode(i: int) -> None:
        got = codec.decode(payloads[i], type_)
        ledger.check(keys.stream(key), got.origin, got.step)

    bare = msgspec.structs.replace(msg, origin=None)
    encode = _time(lambda _i: codec.encode(bare), n)
    stamp = _time(stamped_encode, n)
    decode = _time(lambda i: codec.decode(payloads[i], type_), n)
    check = _time(checked_decode, n)
    assert ledger.losses()[1] == 0  # every one in order: nothing counted
    return {"encode_us": encode, "stamp_encode_us": stamp, "decode_us": decode,
            "decode_check_us": check, "header_bytes": len(payloads[-1]) - len(plain)}


def run(*, quick: bool = False, repeat: int | None = None,
        json_path: str | None = None) -> dict:
    repeat = repeat or (1 if quick else 3)
    n = 2_000 if quick else 20_000
    results = {}
    print(f"stare bench accounting: {repeat} run(s) of {n} messages per case; medians, "
          "us per message")
    print(f"{'case':<8} {'encode':>8} {'+stamp':>8} {'ratio':>6} {'decode':>8} {'+check':>8} "
          f"{'ratio':>6} {'header':>7}")
    for case, (key, msg) in _messages().items():
        runs = [measure(key, msg, n) for _ in range(repeat)]
        med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        med["send_ratio"] = med["stamp_encode_us"] / med["encode_us"]
        med["receive_ratio"] = med["decode_check_us"] / med["decode_us"]
        results[case] = med
        print(f"{case:<8} {med['encode_us']:>8.2f} {med['stamp_encode_us']:>8.2f} "
              f"{med['send_ratio']:>6.2f} {med['decode_us']:>8.2f} "
              f"{med['decode_check_us']:>8.2f} {med['receive_ratio']:>6.2f} "
              f"{int(med['header_bytes']):>5} B")
    if json_path:
        Path(json_path).write_text(json.dumps(results, indent=2) + "\n")
    return results
