"""README's journeys run as written: every ``sh`` block of its "Journeys" section, in order,
with bash from the repository root (``text`` blocks are shown, not run: they need a
display or run until stopped). The guide cannot rot without this test failing.

The long-session journey starts `stare router` on its well-known port; where something
else already listens there, that journey is skipped, saying so.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
from zenoh_fixtures import ROOT, child_env, port_accepts

from stare.services.runtime.config import DEFAULT_ROUTER

README = ROOT / "README.md"
PORT = int(DEFAULT_ROUTER.rsplit(":", 1)[1])


def journeys() -> list[tuple[str, str]]:
    """(title, script) of each ``###`` journey, its ``sh`` blocks joined."""
    text = README.read_text()
    section = text.split("\n## Journeys\n", 1)[1].split("\n## ", 1)[0]
    out = []
    for part in re.split(r"(?m)^### ", section)[1:]:
        title = part.split("\n", 1)[0]
        blocks = re.findall(r"(?ms)^```sh\n(.*?)^```", part)
        if blocks:
            out.append((title, "".join(blocks)))
    return out


def test_the_journeys_are_found():
    titles = [title for title, _ in journeys()]
    assert titles == ["Compare attention policies on a recording",
                      "From video: record the pixel pipeline, replay it",
                      "A long session: the services as separate processes",
                      "Watch it in rerun"], titles


def _run(script: str, timeout: float) -> subprocess.CompletedProcess:
    env = child_env()
    env.pop("PYTHONPATH", None)  # as a user's shell: the venv's install alone
    return subprocess.run(["bash", "-e", "-c", script], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def scripts() -> dict[str, str]:
    if not (ROOT / ".venv" / "bin" / "activate").exists():
        pytest.fail("the journeys use .venv (make creates it): run them through make test")
    return dict(journeys())


def test_compare_policies_on_a_recording(scripts):
    shutil.rmtree(ROOT / "out" / "eval-demo", ignore_errors=True)
    done = _run(scripts["Compare attention policies on a recording"], 600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "summary:" in (ROOT / "out" / "demo" / "run.log").read_text()
    assert (ROOT / "out" / "eval-demo" / "report.json").is_file()
    assert re.search(r"^mmia\s", done.stdout, re.M), done.stdout[-2000:]


def test_record_the_pixel_pipeline_and_replay_it(scripts):
    shutil.rmtree(ROOT / "out" / "video", ignore_errors=True)
    done = _run(scripts["From video: record the pixel pipeline, replay it"], 600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    runs = done.stdout.split("replay finished: end of stream")
    assert len(runs) == 2, done.stdout[-3000:]

    def summary(text: str) -> list[str]:
        return [line.split("|", 1)[1] for line in text.splitlines()
                if line.startswith("launcher") and "summary:" in line]

    live = summary(runs[0].split("tracker finished: end of stream", 1)[1])
    assert live and summary(runs[1]) == live, done.stdout[-3000:]
    assert re.search(r"replay: sent \d+ messages \(frames \d+, preview \d+, tracks \d+;.*"
                     r"dropped 0 .*step timeouts 0", done.stdout), done.stdout[-3000:]


def test_a_long_session_of_separate_services(scripts):
    if port_accepts(PORT):
        pytest.skip(f"something already listens on {DEFAULT_ROUTER}, where the journey "
                    "starts `stare router`")
    shutil.rmtree(ROOT / "out" / "session", ignore_errors=True)
    done = _run(scripts["A long session: the services as separate processes"], 300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    tables = done.stdout.split("SERVICE")[1:]
    assert len(tables) == 2, done.stdout  # before and after the parser's restart
    for service in ("attention", "parser", "recorder"):
        assert re.search(rf"^{service}\s", tables[0], re.M), done.stdout
    pids = [re.search(r"^parser\s+\S+\s+\S+\s+(\d+)", t, re.M) for t in tables]
    assert all(pids), done.stdout
    assert pids[0].group(1) != pids[1].group(1), done.stdout  # a new parser process
    assert re.search(r"^messages: \d+ on \d+ channels", done.stdout, re.M), done.stdout
    assert not port_accepts(PORT), "the journey left its router running"


def test_watch_it_in_rerun(scripts):
    if not (ROOT / "out" / "demo" / "demo.mcap").exists():
        pytest.skip("needs the demo's recording (test_compare_policies_on_a_recording)")
    saved = Path(ROOT / "out" / "demo" / "view.rrd")
    saved.unlink(missing_ok=True)
    done = _run(scripts["Watch it in rerun"], 300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert saved.stat().st_size > 0


def test_every_relative_link_of_the_docs_resolves():
    broken = []
    for page in [README, *sorted((ROOT / "docs").glob("*.md"))]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" in target:
                continue
            if not (page.parent / target).exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}")
    assert not broken, broken


def _anchors(page: Path) -> set[str]:
    """The heading anchors of a Markdown page, as GitHub makes them (lower case, spaces to
    hyphens, punctuation other than hyphens and underscores dropped)."""
    found = set()
    for line in page.read_text().splitlines():
        if line.startswith("#"):
            text = line.lstrip("#").strip().lower()
            found.add(re.sub(r"[^\w\- ]", "", text).replace(" ", "-"))
    return found


def test_every_anchor_of_the_docs_resolves():
    """A page split in two keeps its links: each ``page.md#anchor`` names a heading."""
    broken = []
    for page in [README, *sorted((ROOT / "docs").glob("*.md"))]:
        for target, anchor in re.findall(r"\]\(([^)#\s]*)#([^)\s]+)\)", page.read_text()):
            linked = page.parent / target if target else page
            if linked.suffix == ".md" and linked.exists() and anchor not in _anchors(linked):
                broken.append(f"{page.relative_to(ROOT)}: {target}#{anchor}")
    assert not broken, broken
