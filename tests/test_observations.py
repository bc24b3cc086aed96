"""Observation and confusion CSV files: format, every error, the shipped example."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stare.grammar.model import Grammar, Rule
from stare.parsing.observations import (
    ObservationError,
    Observations,
    format_observations,
    parse_confusion,
    parse_observations,
    read_confusion,
    read_observations,
    simulate_observations,
)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "recordings" / "example-delivery.csv"
VIRAT = ("getout", "open", "unload", "load", "close", "getin", "wander")

GOOD = """# a comment
a,b,c
0.5,0.25,1

,,
 , ,
0,1e-3,.5
  # an indented comment
"""


def test_parse_good_file():
    obs = parse_observations(GOOD, "good.csv")
    assert isinstance(obs, Observations)
    assert obs.terminals == ("a", "b", "c")
    np.testing.assert_array_equal(obs.likelihoods,
                                  [[0.5, 0.25, 1], [1, 1, 1], [1, 1, 1], [0, 1e-3, 0.5]])
    np.testing.assert_array_equal(obs.observed, [True, False, False, True])
    assert obs.lines == (3, 5, 6, 7)  # 1-based line numbers in the file
    assert len(obs) == 4
    steps = list(obs.steps())
    assert steps[1] is None and steps[2] is None
    np.testing.assert_array_equal(steps[0], [0.5, 0.25, 1])
    assert not obs.likelihoods.flags.writeable and not obs.observed.flags.writeable


def test_crlf_bom_and_read_from_file(tmp_path):
    path = tmp_path / "obs.csv"
    path.write_bytes(b"\xef\xbb\xbfa,b\r\n0.1,0.2\r\n,\r\n0.3,0.4\r\n")
    obs = read_observations(path)
    assert obs.terminals == ("a", "b")
    np.testing.assert_array_equal(obs.likelihoods, [[0.1, 0.2], [1, 1], [0.3, 0.4]])
    np.testing.assert_array_equal(obs.observed, [True, False, True])
    assert obs.lines == (2, 3, 4)
    assert obs.source == str(path)
    # Old Mac line ends too.
    obs = parse_observations("a,b\r0.1,0.2\r", "cr.csv")
    assert obs.lines == (2,)


def test_quoted_header_cells_and_spaces():
    obs = parse_observations('"a", b ,c\n 1 , 2,3\n', "q.csv")
    assert obs.terminals == ("a", "b", "c")
    np.testing.assert_array_equal(obs.likelihoods, [[1, 2, 3]])


def test_alphabet_reorders_columns():
    obs = parse_observations("b,a\n0.2,0.8\n", "x.csv", alphabet=("a", "b"))
    assert obs.terminals == ("a", "b")
    np.testing.assert_array_equal(obs.likelihoods, [[0.8, 0.2]])


def err(text, **kwargs) -> ObservationError:
    with pytest.raises(ObservationError) as info:
        parse_observations(text, "obs.csv", **kwargs)
    assert isinstance(info.value, ValueError)
    return info.value


@pytest.mark.parametrize("text, line, column, fragment", [
    ("a,b,c\n0.1,x,0.3\n", 2, "b", "'x' is not a number"),
    ("a,b,c\n0.1,0.2,0.3\n0.1,inf,0.3\n", 3, "b", "'inf' is not a number"),
    ("a,b,c\n0.1,nan,0.3\n", 2, "b", "'nan' is not a number"),
    ("a,b,c\n0.1,1_0,0.3\n", 2, "b", "'1_0' is not a number"),
    ("a,b,c\n0.1,0.2,1e999\n", 2, "c", "too large to be a finite number"),
    ("a,b,c\n-0.1,0.2,0.3\n", 2, "a", "-0.1 is negative"),
    ("# c\na,b,c\n0.1,0.2\n", 3, None, "the row has 2 cells but the header names 3"),
    ("a,b,c\n0.1,0.2,0.3,0.4\n", 2, None, "the row has 4 cells"),
    ("a,b,c\n0.1,,0.3\n", 2, "b", "the cell is empty but others in the row are not"),
    ("a,b,c\n,,0.3\n", 2, "a", "the cell is empty"),
    ("a,b,a\n0.1,0.2,0.3\n", 1, "a", "named twice in the header (columns 1 and 3)"),
    ("a,,c\n0.1,0.2,0.3\n", 1, None, "column 2 has no name"),
    ("a,B,c\n0.1,0.2,0.3\n", 1, "B", "not a valid terminal name"),
    ("a,SKIP,c\n0.1,0.2,0.3\n", 1, "SKIP", "not a valid terminal name"),
    ("0.1,0.2\n0.3,0.4\n", 1, "0.1", "is the header row missing?"),
    ("# only a comment\na,b,c\n\n# more\n", 2, None, "no data rows after the header"),
    ('a,b\n"0.1,0.2\n', 2, None, "malformed CSV"),
])
def test_errors_name_line_and_column(text, line, column, fragment):
    e = err(text)
    assert e.line == line and e.column == column and e.source == "obs.csv"
    assert fragment in str(e)
    where = f"obs.csv:{line}: " if column is None else f"obs.csv:{line}: column {column!r}: "
    assert str(e).startswith(where)


def test_empty_file():
    e = err("\n  \n# nothing\n")
    assert "the file is empty" in str(e) and e.line == 0


def test_missing_terminal_of_a_grammar():
    g = Grammar("delivery", (Rule("S", ("getout", "unload"), 1.0),), "delivery.scfg")
    e = err("getout,load\n0.1,0.2\n", grammars=[g])
    assert e.line == 1
    assert "terminal 'unload' of grammar 'delivery' (delivery.scfg) is not a column" in str(e)
    # All present: fine, extra columns allowed.
    obs = parse_observations("getout,unload,wander\n1,2,3\n", "o.csv", grammars=[g])
    assert obs.terminals == ("getout", "unload", "wander")


def test_alphabet_mismatch():
    e = err("a,b\n1,2\n", alphabet=("a", "b", "c"))
    assert "terminal 'c' of the alphabet is not a column" in str(e)
    e = err("a,b,d\n1,2,3\n", alphabet=("a", "b"))
    assert e.column == "d" and "not in the alphabet" in str(e)


def test_unreadable_and_non_utf8_files(tmp_path):
    with pytest.raises(ObservationError, match="cannot read the file"):
        read_observations(tmp_path / "nope.csv")
    bad = tmp_path / "bad.csv"
    bad.write_bytes(b"a,b\n0.1,0.2\n0.\xff,1\n")
    with pytest.raises(ObservationError, match=r"bad.csv:3: the file is not valid UTF-8"):
        read_observations(bad)


def test_zero_rows_are_observations():
    obs = parse_observations("a,b\n0,0\n", "z.csv")
    assert obs.observed.tolist() == [True]
    np.testing.assert_array_equal(obs.likelihoods, [[0, 0]])


# ------------------------------------------------------------------ confusion

CONF = """b,a,c
0.8,0.1,0.0
0.1,0.7,0.2
0.1,0.2,0.8
"""


def test_confusion_is_reordered_to_the_alphabet(tmp_path):
    path = tmp_path / "c.csv"
    path.write_text(CONF)
    c = read_confusion(path, ("a", "b", "c"))
    # header order b, a, c: row i reports header[i], column j is true header[j]
    expected = np.array([[0.7, 0.1, 0.2], [0.1, 0.8, 0.0], [0.2, 0.1, 0.8]])
    np.testing.assert_allclose(c, expected)
    np.testing.assert_allclose(c.sum(axis=0), 1.0)


@pytest.mark.parametrize("text, line, column, fragment", [
    ("a,b\n0.5,0.5\n0.5,0.5\n", 1, None, "terminal 'c' of the observations is not a column"),
    ("a,b,c,d\n" + "1,0,0,0\n" * 4, 1, "d", "not a terminal of the observations"),
    ("a,b,c\n1,0,0\n0,1,0\n", 3, None, "the matrix has 2 rows but must have 3"),
    ("a,b,c\n1,0,0\n0,1,0\n0,0,1\n0,0,0\n", 5, None, "too many rows"),
    ("a,b,c\n1,0\n0,1,0\n0,0,1\n", 2, None, "the matrix must be square"),
    ("a,b,c\n1,0,0\n0,1,x\n0,0,1\n", 3, "c", "'x' is not a number"),
    ("a,b,c\n0.9,0,0\n0,1,0\n0,0,1\n", 1, "a", "the column sums to 0.9, not 1"),
    ("a,b,c\n1,0,0\n0,1,-1\n0,0,2\n", 3, "c", "-1 is negative"),
    ("", 0, None, "the confusion file is empty"),
])
def test_confusion_errors(text, line, column, fragment):
    with pytest.raises(ObservationError) as info:
        parse_confusion(text, "c.csv", ("a", "b", "c"))
    e = info.value
    assert (e.line, e.column) == (line, column)
    assert fragment in str(e)


# ------------------------------------------------------------------ simulation


def test_simulation_follows_the_noise_model():
    rng = np.random.default_rng(0)
    symbols = ["a"] * 3000
    obs = simulate_observations(symbols, ("a", "b"), rng, decimals=None)
    assert obs.likelihoods[:, 0].mean() == pytest.approx(0.85, abs=0.01)
    assert obs.likelihoods[:, 1].mean() == pytest.approx(0.15, abs=0.01)
    assert obs.likelihoods.min() >= 0.01 and obs.likelihoods.max() <= 1.0
    with_missing = simulate_observations(symbols, ("a", "b"), np.random.default_rng(0),
                                         missing=[5], decimals=None)
    assert not with_missing.observed[5]
    keep = np.arange(3000) != 5
    np.testing.assert_array_equal(with_missing.likelihoods[keep], obs.likelihoods[keep])


def test_format_round_trips():
    obs = simulate_observations(["a", "b", "a"], ("a", "b"), np.random.default_rng(1),
                                missing=[1])
    text = format_observations(obs, comments=["hello"])
    assert text.startswith("# hello\na,b\n")
    back = parse_observations(text, "x.csv")
    np.testing.assert_array_equal(back.likelihoods, obs.likelihoods)
    np.testing.assert_array_equal(back.observed, obs.observed)


def test_shipped_example_is_reproducible():
    """recordings/example-delivery.csv is what its header comment says it is."""
    obs = read_observations(EXAMPLE)
    assert obs.terminals == VIRAT
    plan = [("getout", 5), ("wander", 3), ("open", 4), ("wander", 2), ("unload", 8),
            ("wander", 3), ("close", 5), ("wander", 3), ("getin", 7)]
    symbols = [s for s, n in plan for _ in range(n)]
    again = simulate_observations(symbols, VIRAT, np.random.default_rng(6),
                                  missing=[6, 14, 15, 26, 34])
    assert len(obs) == 40
    np.testing.assert_array_equal(obs.observed, again.observed)
    np.testing.assert_allclose(obs.likelihoods, again.likelihoods, atol=1e-12)
    assert (~obs.observed).sum() == 5
