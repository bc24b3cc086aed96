"""Arbitrary annotation file content never crashes the VIRAT readers."""


from hypothesis import given
from hypothesis import strategies as st
from virat_helpers import write

from stare.virat import (
    EVENTS_SUFFIX,
    MAPPING_SUFFIX,
    OBJECTS_SUFFIX,
    TERMINALS,
    AnnotationIssue,
    load_clip,
    parse_events,
    parse_mapping,
    parse_objects,
    read_events,
    read_mapping,
    read_objects,
)

# --------------------------------------------------------------------------- robustness

token = st.one_of(
    st.integers(-3, 14).map(str),
    st.sampled_from(
        [
            "",
            " ",
            "\t",
            "\r",
            "\r\n",
            "\n",
            "x",
            "1.5",
            "-",
            "+7",
            "99999999999",
            "\x00",
            "\u0665",
            "1e3",
            "\ufeff",
        ]
    ),
)
near_valid = st.lists(st.lists(token, max_size=20).map(" ".join), max_size=12).map("\n".join)
garbage = st.one_of(near_valid, st.text(max_size=300), st.binary(max_size=300))


def as_bytes(value) -> bytes:
    return value if isinstance(value, bytes) else value.encode("utf-8", errors="surrogatepass")


@given(garbage, garbage, garbage)
def test_arbitrary_content_never_crashes(tmp_path_factory, objects, events, mapping):
    prefix = write(
        tmp_path_factory.mktemp("fuzz"),
        "clip",
        objects=as_bytes(objects),
        events=as_bytes(events),
        mapping=as_bytes(mapping),
    )
    for reader, suffix in (
        (read_objects, OBJECTS_SUFFIX),
        (read_events, EVENTS_SUFFIX),
        (read_mapping, MAPPING_SUFFIX),
    ):
        records, issues = reader(str(prefix) + suffix)
        assert all(isinstance(i, AnnotationIssue) and i.path.endswith(suffix) for i in issues)
        assert all(i.line is None or i.line >= 1 for i in issues)
    for parse, text in ((parse_objects, objects), (parse_events, events), (parse_mapping, mapping)):
        if isinstance(text, str):
            parse(text)
    clip = load_clip(prefix)
    for step in clip.steps(15, n_frames=min(clip.n_frames, 3000)):
        assert all(t.symbol in TERMINALS for t in step.tracks)
    clip.activity_labels()
    clip.event_spans()

