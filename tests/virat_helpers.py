"""Hand-made VIRAT annotation files and symbol runs shared by tests/test_virat*.py."""

from pathlib import Path

from stare.virat import EVENTS_SUFFIX, MAPPING_SUFFIX, OBJECTS_SUFFIX


def write(tmp: Path, name: str, *, objects=None, events=None, mapping=None) -> Path:
    """Write hand-made annotation texts (None: no file) and return the clip prefix."""
    prefix = tmp / name
    for text, suffix in (
        (objects, OBJECTS_SUFFIX),
        (events, EVENTS_SUFFIX),
        (mapping, MAPPING_SUFFIX),
    ):
        if text is not None:
            Path(str(prefix) + suffix).write_bytes(text.encode() if isinstance(text, str) else text)
    return prefix


def person_rows(object_id: int, frames, object_type: int = 1) -> str:
    frames = list(frames)
    return "".join(f"{object_id} {len(frames)} {f} {f} 20 30 40 {object_type}\n" for f in frames)


def mapping_line(event_id, event_type, start, end, ids, n_flags=6) -> str:
    flags = " ".join("1" if i in ids else "0" for i in range(n_flags))
    return f"{event_id} {event_type} {end - start + 1} {start} {end} {len(ids)} {flags}\n"


def runs(symbols: dict[int, str]) -> list[tuple[int, int, str]]:
    """Collapse {step: symbol} into (first step, last step, symbol) runs."""
    out: list[list] = []
    for step, symbol in sorted(symbols.items()):
        if out and out[-1][2] == symbol and out[-1][1] == step - 1:
            out[-1][1] = step
        else:
            out.append([step, step, symbol])
    return [tuple(r) for r in out]

