"""Symbol discovery (thesis chapter 5): clustering, the Pareto filter and votes, the
symbol file and the segment files, and a seeded small run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stare.discovery.clustering import candidate_systems, ward_tree
from stare.discovery.pareto import pareto_front, ranked, votes
from stare.discovery.segments import Segments, read_segments, write_npz
from stare.discovery.symbols import SymbolSet, load_symbols, save_symbols


def test_ward_tree_and_cuts_against_a_hand_example():
    # two tight pairs far apart on a line: 0, 1 and 10, 11
    x = np.array([[0.0], [1.0], [10.0], [11.0]])
    tree = ward_tree(x)
    # eq. 5.3: the pairs merge at sqrt(2*1*1/2) * 1 = 1; the two pairs (means 0.5 and
    # 10.5, two points each) at sqrt(2*2*2/4) * 10 = sqrt(2) * 10
    assert sorted(tree[:, 2]) == pytest.approx([1.0, 1.0, 10 * math.sqrt(2)])
    systems = candidate_systems(x, 3)
    assert [s.kappa for s in systems] == [1, 2, 3]
    one, two, three = systems
    assert one.labels.tolist() == [0, 0, 0, 0] and one.means.tolist() == [[5.5]]
    assert two.labels.tolist() == [0, 0, 1, 1]
    assert two.means.tolist() == [[0.5], [10.5]]
    assert two.height == pytest.approx(10 * math.sqrt(2))
    # eq. 5.2 at the top link, depth 3: heights (1, 1, 10 sqrt 2), sample deviation
    h = np.array([1.0, 1.0, 10 * math.sqrt(2)])
    assert two.inconsistency == pytest.approx((h[2] - h.mean()) / h.std(ddof=1))
    assert len(set(three.labels.tolist())) == 3 and three.height == pytest.approx(1.0)


def test_candidate_systems_refuse_more_symbols_than_distinct_segments():
    with pytest.raises(ValueError, match="only 2 distinct"):
        candidate_systems(np.array([[0.0], [0.0], [1.0]]), 3)
    with pytest.raises(ValueError, match="NaN"):
        ward_tree(np.array([[0.0], [np.nan]]))


def test_pareto_filter_and_votes_against_hand_computed_points():
    # (model, data) points of three systems
    points = np.array([
        [1.0, 9.0],   # A: front (least model length)
        [2.0, 10.0],  # A: worse than (1, 9) in both -> out
        [3.0, 5.0],   # B: front
        [4.0, 5.0],   # B: equal data to (3, 5), larger model: not larger in both -> kept
        [5.0, 6.0],   # B: worse than (3, 5) -> out
        [6.0, 2.0],   # C: front
        [6.0, 2.0],   # C: the same point twice: neither is larger in both -> both kept
        [7.0, 3.0],   # C: worse than (6, 2) -> out
    ])
    owners = ["A", "A", "B", "B", "B", "C", "C", "C"]
    assert pareto_front(points).tolist() == [True, False, True, True, False, True, True,
                                             False]
    tally = votes(points, owners, ["A", "B", "C", "D"])
    assert tally == {"A": 1, "B": 2, "C": 2, "D": 0}
    assert ranked(tally) == ["B", "C", "A", "D"]  # ties keep the order given
    assert ranked(tally, 1) == ["B"]
    with pytest.raises(ValueError, match="n x 2"):
        pareto_front(np.zeros((3, 3)))


def test_soft_labels_and_the_symbol_file_round_trip(tmp_path):
    symbols = SymbolSet(("a", "b"), np.array([[0.0, 0.0], [1.0, 0.0]]), 0.25)
    x = np.array([[0.0, 0.0], [0.5, 0.0], [1.2, 0.1]])
    soft = symbols.soft_labels(x)
    assert soft.sum(axis=1) == pytest.approx(np.ones(3))
    assert soft[0, 0] > 0.99 and soft[1].tolist() == pytest.approx([0.5, 0.5])
    assert symbols.label(x) == ["a", "a", "b"]  # a tie goes to the first
    path = tmp_path / "symbols.json"
    save_symbols(symbols, path)
    back = load_symbols(path)
    assert back.names == symbols.names and back.sigma == symbols.sigma
    assert np.array_equal(back.means, symbols.means)
    assert np.array_equal(back.soft_labels(x), soft)
    path.write_text(path.read_text().replace('"sigma"', '"sigmas"'))
    with pytest.raises(ValueError, match="key 'sigma' is missing"):
        load_symbols(path)


def test_segment_files_group_rows_into_demonstrations_and_name_bad_lines(tmp_path):
    csv = tmp_path / "segments.csv"
    csv.write_text("sequence,x,y,truth\nd1,0,1,a\nd2,2,3,b\nd1,4,5,c\n")
    seg = read_segments(csv)
    assert seg.names == ["d1", "d2"] and seg.columns == ("x", "y")
    assert seg.vectors[0].tolist() == [[0, 1], [4, 5]] and seg.truth == [("a", "c"), ("b",)]
    npz = tmp_path / "segments.npz"
    write_npz(npz, seg)
    again = read_segments(npz)
    assert again.names == seg.names and again.truth == seg.truth
    assert all(np.array_equal(a, b) for a, b in zip(again.vectors, seg.vectors, strict=True))
    csv.write_text("sequence,x\nd1,0\nd1,oops\n")
    with pytest.raises(ValueError, match=r"segments.csv:3: column 'x' is not a number"):
        read_segments(csv)
    csv.write_text("id,x\nd1,0\n")
    with pytest.raises(ValueError, match="no 'sequence' column"):
        read_segments(csv)
    np.savez(npz, vectors=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="key 'sequence' is missing"):
        read_segments(npz)
    assert isinstance(seg, Segments)


def _tiny_segments(path, seed=0):
    """Demonstrations of (a b)^n, n = 1..3 twice, a and b two well-separated points."""
    rng = np.random.default_rng(seed)
    centres = {"a": (0.0, 0.0), "b": (1.0, 1.0)}
    lines = ["sequence,x,y,truth"]
    for d, n in enumerate((1, 2, 3, 1, 2, 3)):
        for s in "ab" * n:
            x, y = np.array(centres[s]) + rng.normal(0, 0.05, 2)
            lines.append(f"demo{d},{x:.4f},{y:.4f},{s}")
    path.write_text("\n".join(lines) + "\n")


def test_a_seeded_small_discover_run_writes_symbols_and_a_grammar_that_parse_reads(
        tmp_path, capsys):
    from stare.cli.main import main
    from stare.grammar.reader import load_grammar

    csv = tmp_path / "seg.csv"
    _tiny_segments(csv)
    out = tmp_path / "out"
    assert main(["discover", str(csv), "--out", str(out), "--max-symbols", "3",
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "| kappa |" in printed and "ranked by votes: psi_2" in printed
    # S and accuracy from the truth column: psi_1 cannot tell a from b, psi_2 can
    rows = {line.split("|")[1].strip(): line.split("|")[-3:-1]
            for line in printed.splitlines() if line.startswith("| ") and "kappa" not in line}
    assert [c.strip() for c in rows["1"]] == ["0.00", "0.50"]
    assert [c.strip() for c in rows["2"]] == ["1.00", "1.00"]
    symbols = load_symbols(out / "symbols.json")
    assert len(symbols.names) == 2
    assert symbols.label(np.array([[0.0, 0.0], [1.0, 1.0]])) == ["a", "b"]
    grammar = load_grammar(out / "grammar.scfg")
    assert set(grammar.terminals) == {"a", "b"}
    assert (out / "scatter.png").stat().st_size > 0
    # the symbols label new segments for `stare parse`, which reads the grammar
    from stare.discovery.symbols import observation_text

    obs = tmp_path / "obs.csv"
    obs.write_text(observation_text(symbols, np.array([[0.0, 0.1], [0.9, 1.0]] * 2)))
    assert main(["parse", str(out / "grammar.scfg"), "--obs", str(obs)]) == 0
    capsys.readouterr()
    csv.write_text("sequence,x\nd1,1\nd1,x\n")
    assert main(["discover", str(csv), "--out", str(out)]) == 2
    assert "seg.csv:3: column 'x' is not a number" in capsys.readouterr().err


def test_simulated_hanoi_segments():
    from stare.discovery import hanoi

    train, test = hanoi.dataset(0)
    assert [len(d.truth) for d in train] == [9, 9, 9, 21, 21, 21]
    assert [len(d.truth) for d in test] == [45] * 3
    assert train[0].truth == ("l", "a", "d", "l", "b", "d", "l", "c", "d")
    assert train[0].vectors.shape == (9, 10) and (train[0].vectors >= 0).all()
    assert np.array_equal(hanoi.dataset(0)[0][3].vectors, train[3].vectors)
    # a lift rises, a drop falls, a transfer moves sideways over the towers it spans
    clean = {s: hanoi.histogram(hanoi._track(s, a, b, np.random.default_rng(1)))
             for s, a, b in (("l", 1, 1), ("d", 3, 3), ("a", 1, 2), ("c", 3, 2))}
    assert clean["l"][6] > 0.5 and clean["d"][7] > 0.5
    assert clean["a"][:2].sum() > 0.4 and clean["a"][3:5].sum() == 0
    assert clean["c"][3:5].sum() > 0.4 and clean["c"][:2].sum() == 0
