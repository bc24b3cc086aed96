"""What the loop is fed: clips and grammars, checked (`InputError` names what is wrong).

The annotation source and parser services load theirs with these, and so does the
in-process evaluation, so a clip or grammar directory is read the same way everywhere.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

from stare.grammar.compiled import CompiledGrammar
from stare.grammar.model import Grammar
from stare.grammar.reader import load_grammar
from stare.virat import TERMINALS, Clip, issue_lines, list_clips, load_clip

__all__ = ["InputError", "load_clips", "load_grammars"]


class InputError(ValueError):
    """Bad loop input: no clips, no grammars, grammars for another alphabet or with
    clashing names."""


def load_grammars(source: str | Path | Sequence[str | Path | Grammar | CompiledGrammar],
                  alphabet: Sequence[str] = TERMINALS) -> tuple[CompiledGrammar, ...]:
    """Grammars compiled for ``alphabet`` from a directory of ``.scfg`` files (sorted), a
    list of files, or `Grammar`/`CompiledGrammar` objects. Each is named after its file
    stem, which must be an activity label to be scored."""
    if isinstance(source, str | Path):
        path = Path(source)
        if path.is_dir():
            items: list = sorted(path.glob("*.scfg"))
            if not items:
                raise InputError(f"no .scfg grammar files in {path}")
        else:
            items = [path]
    else:
        items = list(source)
    if not items:
        raise InputError("no grammars given")
    out = []
    alphabet = tuple(alphabet)
    for item in items:
        if isinstance(item, CompiledGrammar):
            if item.alphabet != alphabet:
                raise InputError(
                    f"grammar {item.grammar.name!r} is compiled for another alphabet")
            out.append(item)
        elif isinstance(item, Grammar):
            out.append(CompiledGrammar(item, alphabet))
        else:
            out.append(CompiledGrammar(load_grammar(item), alphabet))
    names = [c.grammar.name for c in out]
    if len(set(names)) != len(names):
        raise InputError(f"grammar names must be unique, got {names}")
    return tuple(out)


def _checked(clip: Clip) -> Clip:
    """``clip`` unless one of its files holds no valid record at all: random bytes in an
    objects file would otherwise evaluate as a clip without people, 0 tracks, exit 0."""
    files = clip.files
    found = {"objects": clip.objects, "events": clip.events, "mapping": clip.mapping}
    for kind, path in (("objects", files.objects if files else None),
                       ("events", files.events if files else None),
                       ("mapping", files.mapping if files else None)):
        if path is None or found[kind]:
            continue
        bad = [i for i in clip.issues if i.path == str(path) and i.skipped]
        if kind == "objects" or bad:  # events and mapping may be empty; objects may not
            detail = "\n".join(issue_lines(bad, first=3)) if bad else "the file is empty"
            raise InputError(f"{path}: no valid {kind} record, so nothing to evaluate "
                             f"(check that this is a VIRAT {kind} file): {detail}")
    return clip


def load_clips(source: str | Path | Iterable[str | Path | Clip]) -> tuple[Clip, ...]:
    """Clips from a directory (every clip in it), a prefix, or a list of those or `Clip`s."""
    items = [source] if isinstance(source, str | Path | Clip) else list(source)
    out: list[Clip] = []
    for item in items:
        if isinstance(item, Clip):
            out.append(item)
            continue
        path = Path(item)
        if path.is_dir():
            prefixes = list_clips(path)
            if not prefixes:
                raise InputError(f"no VIRAT clips (*.viratdata.objects.txt) in {path}")
            out += [_checked(load_clip(p)) for p in prefixes]
        else:
            out.append(_checked(load_clip(path)))
    if not out:
        raise InputError("no clips given")
    return tuple(out)
