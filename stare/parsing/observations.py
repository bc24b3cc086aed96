"""Observation files: one person's soft detector output, one row per time step.

Format (CSV, UTF-8, an optional byte-order mark, LF or CRLF line ends)::

    # comment lines start with '#'
    getout,open,unload,load,close,getin,wander
    0.91,0.12,0.05,0.20,0.11,0.01,0.16
    ,,,,,,
    0.77,0.31,0.02,0.13,0.16,0.08,0.29

* The first non-comment line is the header: the terminal names, which are
  the alphabet, in the order of the likelihoods. Names follow the grammar
  files' rule for terminals (a lower-case letter, then letters, digits and
  underscores) and must be unique.
* Every further line is one time step: a non-negative finite likelihood per
  terminal (any scale; the parser only uses ratios within a row), written as
  a plain decimal number (``0.5``, ``1e-3``; not ``inf`` or ``nan``).
* A row whose cells are all empty (``,,,,,,``) is a missing observation: the
  person was not looked at. It reads as a row of ones with ``observed``
  False.
* Lines that are empty or only whitespace are skipped (so a trailing newline
  or blank separator lines are harmless), and so are lines whose first
  non-blank character is ``#``. Consequently a missing observation must be
  written with its commas; with a one-terminal alphabet it cannot be written
  at all (such an alphabet leaves nothing to recognise anyway).

Errors raise `ObservationError` (a `ValueError`) whose text reads
``file:line: column 'name': what is wrong; what to do``, with the 1-based line
number in the file.

`read_confusion` reads a detector confusion matrix in the same CSV dialect,
and `simulate_observations` draws observations with the thesis' noise model
(used to make recordings/example-delivery.csv).
"""

from __future__ import annotations

import csv
import math
import os
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stare.grammar.model import Grammar

__all__ = [
    "ObservationError",
    "Observations",
    "format_observations",
    "parse_confusion",
    "parse_observations",
    "read_confusion",
    "read_observations",
    "simulate_observations",
]

_TERMINAL = re.compile(r"[a-z][A-Za-z0-9_]*")
# Plain decimal literals only, as in the grammar files: float() would also take
# "inf", "nan", "1_000" and "0x1p3".
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_LINE_BREAK = re.compile(r"\r\n|\r|\n")


class ObservationError(ValueError):
    """A problem with an observation (or confusion) file, located by line and column."""

    def __init__(self, message: str, source: str = "<string>", line: int = 0,
                 column: str | None = None):
        self.message = message
        self.source = source
        self.line = line
        self.column = column
        where = source if line <= 0 else f"{source}:{line}"
        if column is not None:
            where += f": column {column!r}"
        super().__init__(f"{where}: {message}")


@dataclass(frozen=True, eq=False)
class Observations:
    """A parsed observation file.

    ``likelihoods[i]`` is step i's likelihood vector over ``terminals`` (all
    ones for a missing step, where ``observed[i]`` is False); ``lines[i]`` is
    its line number in the file. Arrays are read-only.
    """

    terminals: tuple[str, ...]
    likelihoods: np.ndarray
    observed: np.ndarray
    source: str = "<string>"
    lines: tuple[int, ...] = ()

    def __len__(self) -> int:
        return len(self.observed)

    def steps(self) -> Iterator[np.ndarray | None]:
        """Each step's likelihoods, or None for a missing observation (what the parsers take)."""
        for lik, seen in zip(self.likelihoods, self.observed, strict=True):
            yield lik if seen else None


# ------------------------------------------------------------------ reading


def _read_text(path: str | os.PathLike) -> tuple[str, str]:
    source = os.fsdecode(path)
    try:
        data = Path(source).read_bytes()
    except OSError as error:
        raise ObservationError(
            f"cannot read the file ({error.strerror or error}): check that the path names a "
            "readable file", source) from error
    try:
        return data.decode("utf-8-sig"), source
    except UnicodeDecodeError as error:
        line = data.count(b"\n", 0, error.start) + 1
        raise ObservationError(
            f"the file is not valid UTF-8 (byte 0x{data[error.start]:02x}): save it as UTF-8",
            source, line) from error


def _rows(text: str, source: str) -> Iterator[tuple[int, list[str]]]:
    """(line number, stripped cells) of every line that is not blank or a comment."""
    if text.startswith("\ufeff"):
        text = text[1:]
    for number, line in enumerate(_LINE_BREAK.split(text), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        try:
            cells = next(csv.reader([line], strict=True))
        except csv.Error as error:
            raise ObservationError(f"malformed CSV ({error}): check the quoting", source,
                                   number) from None
        yield number, [c.strip() for c in cells]


def _header(cells: list[str], number: int, source: str) -> tuple[str, ...]:
    seen: dict[str, int] = {}
    for j, name in enumerate(cells, start=1):
        if not name:
            raise ObservationError(
                f"the header's column {j} has no name: the header must name one terminal per "
                "column", source, number)
        if name in seen:
            raise ObservationError(
                f"terminal named twice in the header (columns {seen[name]} and {j}): every "
                "column must be a different terminal", source, number, name)
        if not _TERMINAL.fullmatch(name):
            raise ObservationError(
                "not a valid terminal name: terminals start with a lower-case letter followed "
                "by letters, digits and underscores, as in the grammar files (is the header "
                "row missing?)", source, number, name)
        seen[name] = j
    return tuple(cells)


def _number(cell: str, number: int, name: str, source: str, what: str) -> float:
    if not _NUMBER.fullmatch(cell):
        raise ObservationError(
            f"{cell!r} is not a number: write {what} as a plain decimal number such as 0.25",
            source, number, name)
    value = float(cell)
    if not math.isfinite(value):
        raise ObservationError(
            f"{cell} is too large to be a finite number: {what} must be finite", source, number,
            name)
    if value < 0.0:
        raise ObservationError(
            f"{cell} is negative: {what} must be non-negative", source, number, name)
    return value


def parse_observations(text: str, source: str = "<string>",
                       alphabet: Sequence[str] | None = None, *,
                       grammars: Sequence[Grammar] = ()) -> Observations:
    """Parse the text of an observation file (see the module docstring for the format).

    ``alphabet``, if given, must be the header's terminals in some order;
    the columns are then returned in ``alphabet`` order. Every terminal of
    every grammar in ``grammars`` must be a column.
    """
    rows = _rows(text, source)
    try:
        header_line, cells = next(rows)
    except StopIteration:
        raise ObservationError(
            "the file is empty: it needs a header row of terminal names and one row of "
            "likelihoods per time step", source) from None
    terminals = _header(cells, header_line, source)
    width = len(terminals)
    for grammar in grammars:
        for symbol in grammar.terminals:
            if symbol not in terminals:
                raise ObservationError(
                    f"terminal {symbol!r} of grammar {grammar.name!r} ({grammar.source}) is not "
                    f"a column: add a {symbol!r} column with its detector's likelihoods",
                    source, header_line)
    order = None
    if alphabet is not None:
        alphabet = tuple(alphabet)
        for symbol in alphabet:
            if symbol not in terminals:
                raise ObservationError(
                    f"terminal {symbol!r} of the alphabet is not a column: add it",
                    source, header_line)
        for symbol in terminals:
            if symbol not in alphabet:
                raise ObservationError(
                    f"not in the alphabet ({', '.join(alphabet)}): remove the column or add "
                    "the terminal to the alphabet", source, header_line, symbol)
        order = [terminals.index(a) for a in alphabet]

    values: list[list[float]] = []
    observed: list[bool] = []
    lines: list[int] = []
    for number, cells in rows:
        if len(cells) != width:
            raise ObservationError(
                f"the row has {len(cells)} cells but the header names {width} terminals: give "
                "one likelihood per terminal, or leave every cell empty (commas only) for a "
                "missing observation", source, number)
        empty = [not c for c in cells]
        if all(empty):
            values.append([1.0] * width)
            observed.append(False)
        else:
            if any(empty):
                name = terminals[empty.index(True)]
                raise ObservationError(
                    "the cell is empty but others in the row are not: fill it in, or leave "
                    "every cell of the row empty to mark a missing observation",
                    source, number, name)
            values.append([_number(c, number, terminals[j], source, "a likelihood")
                           for j, c in enumerate(cells)])
            observed.append(True)
        lines.append(number)
    if not values:
        raise ObservationError(
            "no data rows after the header: add one row of likelihoods per time step",
            source, header_line)
    lik = np.array(values, dtype=float)
    if order is not None:
        lik = lik[:, order]
        terminals = alphabet
    lik.setflags(write=False)
    seen = np.array(observed, dtype=bool)
    seen.setflags(write=False)
    return Observations(terminals, lik, seen, source, tuple(lines))


def read_observations(path: str | os.PathLike, alphabet: Sequence[str] | None = None, *,
                      grammars: Sequence[Grammar] = ()) -> Observations:
    """Read an observation file; see `parse_observations`."""
    text, source = _read_text(path)
    return parse_observations(text, source, alphabet, grammars=grammars)


def parse_confusion(text: str, source: str, alphabet: Sequence[str]) -> np.ndarray:
    """Parse a confusion-matrix CSV into C[r, q] = P(report r | true q) in ``alphabet`` order.

    The header names the terminals (the alphabet, in any order); row i is
    "the detector reports header[i]" and column j "the true symbol is
    header[j]", so the file is square and every column must sum to 1
    (within 1e-6). Comments and blank lines as in observation files.
    """
    alphabet = tuple(alphabet)
    rows = _rows(text, source)
    try:
        header_line, cells = next(rows)
    except StopIteration:
        raise ObservationError(
            "the confusion file is empty: it needs a header row of terminal names and one row "
            "per reported terminal", source) from None
    terminals = _header(cells, header_line, source)
    for symbol in terminals:
        if symbol not in alphabet:
            raise ObservationError(
                f"not a terminal of the observations ({', '.join(alphabet)}): the confusion "
                "matrix must be over the same terminals", source, header_line, symbol)
    for symbol in alphabet:
        if symbol not in terminals:
            raise ObservationError(
                f"terminal {symbol!r} of the observations is not a column of the confusion "
                "matrix: add its row and column", source, header_line)
    n = len(terminals)
    matrix: list[list[float]] = []
    last = header_line
    for number, cells in rows:
        if len(matrix) == n:
            raise ObservationError(
                f"too many rows: the matrix is {n}x{n}, one row per reported terminal in "
                "header order", source, number)
        if len(cells) != n:
            raise ObservationError(
                f"the row has {len(cells)} cells but the header names {n} terminals: the "
                "matrix must be square", source, number)
        matrix.append([_number(c, number, terminals[j], source, "a probability")
                       for j, c in enumerate(cells)])
        last = number
    if len(matrix) != n:
        raise ObservationError(
            f"the matrix has {len(matrix)} rows but must have {n}, one per reported terminal "
            "in header order", source, last)
    c = np.array(matrix, dtype=float)
    for j, name in enumerate(terminals):
        total = float(c[:, j].sum())
        if abs(total - 1.0) > 1e-6:
            raise ObservationError(
                f"the column sums to {total:.9g}, not 1: column q holds P(report r | true q) "
                "over all reports r", source, header_line, name)
    order = [terminals.index(a) for a in alphabet]
    return c[np.ix_(order, order)]


def read_confusion(path: str | os.PathLike, alphabet: Sequence[str]) -> np.ndarray:
    """Read a confusion-matrix file; see `parse_confusion`."""
    text, source = _read_text(path)
    return parse_confusion(text, source, alphabet)


# ------------------------------------------------------- writing, simulating


def simulate_observations(symbols: Sequence[str], alphabet: Sequence[str],
                          rng: np.random.Generator, *, missing: Sequence[int] = (),
                          true_mean: float = 0.85, other_mean: float = 0.15, sd: float = 0.1,
                          low: float = 0.01, high: float = 1.0,
                          decimals: int | None = 3) -> Observations:
    """Noisy soft detector output for a true symbol sequence (the thesis' noise model).

    At each step the true symbol's likelihood is drawn from N(true_mean, sd)
    and every other terminal's from N(other_mean, sd), all clipped to
    [low, high] and rounded to ``decimals`` (None: no rounding). Steps whose
    0-based index is in ``missing`` are missing observations (they still
    consume their draws, so the other rows do not depend on ``missing``).
    """
    alphabet = tuple(alphabet)
    index = {a: i for i, a in enumerate(alphabet)}
    n = len(symbols)
    lik = rng.normal(other_mean, sd, size=(n, len(alphabet)))
    for t, symbol in enumerate(symbols):
        lik[t, index[symbol]] = rng.normal(true_mean, sd)
    lik = np.clip(lik, low, high)
    if decimals is not None:
        lik = np.round(lik, decimals)
    observed = np.ones(n, dtype=bool)
    observed[list(missing)] = False
    lik[~observed] = 1.0
    lik.setflags(write=False)
    observed.setflags(write=False)
    return Observations(alphabet, lik, observed, "<simulated>",
                        tuple(range(1, n + 1)))


def format_observations(obs: Observations, comments: Sequence[str] = (),
                        decimals: int = 3) -> str:
    """The CSV text of ``obs`` (missing rows as empty cells), after ``# `` comment lines."""
    out = [f"# {c}".rstrip() for c in comments]
    out.append(",".join(obs.terminals))
    for lik, seen in zip(obs.likelihoods, obs.observed, strict=True):
        if seen:
            out.append(",".join(f"{v:.{decimals}f}" for v in lik))
        else:
            out.append("," * (len(obs.terminals) - 1))
    return "\n".join(out) + "\n"
