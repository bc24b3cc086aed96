"""Damaged annotation files are never quiet: their issues are shown as a count and the
first few lines, and a file without one valid record is an error, not an empty clip."""

from __future__ import annotations

import logging
import random

import pytest
from zenoh_fixtures import ROOT

from stare.cli.main import main
from stare.loop.inputs import InputError, load_clips
from stare.services.annotations import load_source_clip
from stare.virat import AnnotationIssue, issue_lines

GRAMMARS = ROOT / "pipelines" / "virat" / "grammars"


@pytest.fixture
def clip(tmp_path):
    from stare.synth.annotations import make_clip

    (tmp_path / "clips").mkdir()
    return make_clip(tmp_path / "clips" / "SEED", people_at_once=2, seconds=4.0, seed=1)


def _eval(tmp_path, clip_dir) -> int:
    return main(["eval", "--annotations", str(clip_dir), "--grammars", str(GRAMMARS),
                 "--policies", "random", "--seeds", "1", "--out", str(tmp_path / "out"),
                 "--no-progress"])


def test_an_objects_file_of_random_bytes_is_an_error(tmp_path, clip, capsys):
    objects = clip.files.objects
    objects.write_bytes(random.Random(0).randbytes(4096))
    with pytest.raises(InputError, match="no valid objects record"):
        load_clips(objects.parent)
    assert _eval(tmp_path, objects.parent) == 2
    err = capsys.readouterr().err
    assert f"{objects}: no valid objects record" in err
    assert f"{objects}:1:" in err  # the first bad lines, by number


def test_an_empty_objects_file_is_an_error(tmp_path, clip):
    clip.files.objects.write_text("")
    with pytest.raises(InputError, match="the file is empty"):
        load_clips(clip.files.objects.parent)


def test_bad_lines_are_counted_and_the_first_shown(tmp_path, clip, capsys):
    objects = clip.files.objects
    lines = objects.read_text().splitlines()
    bad = set(range(0, len(lines), 3))  # a third of the lines
    objects.write_text("\n".join("garbage here" if i in bad else line
                                 for i, line in enumerate(lines)) + "\n")
    assert _eval(tmp_path, objects.parent) == 0
    err = capsys.readouterr().err
    assert f"warning: SEED: {len(bad)} annotation issues in 1 file ({len(bad)} records " \
           "skipped); the first 5:" in err
    assert f"{objects}:1:" in err and f"{objects}:4:" in err
    assert f"{objects}:{3 * 5 + 1}:" not in err  # the sixth is counted, not shown


def test_the_annotation_source_logs_the_issues(clip, caplog):
    objects = clip.files.objects
    objects.write_text("bad line\n" + objects.read_text())
    with caplog.at_level(logging.WARNING, logger="stare.services.annotations"):
        load_source_clip(str(objects.parent))
    assert "1 annotation issue in 1 file (1 record skipped):" in caplog.text
    assert f"{objects}:1:" in caplog.text


def test_a_whole_clip_has_no_issue_lines(clip):
    assert load_clips(clip.files.objects.parent)[0].issues == ()
    assert issue_lines([]) == []
    kept = AnnotationIssue("m.txt", None, "disagrees", skipped=False)
    assert issue_lines([kept]) == ["1 annotation issue in 1 file (0 records skipped):",
                                   "  m.txt: disagrees (kept)"]
