"""The experiments on tiny sizes: their generators, tables and plots."""

import numpy as np

from stare.cli.main import main
from stare.induction.experiments import balls, hanoi, pruning


def _legal(moves):
    """Play the symbols on three towers of 4 disks; True if every move is legal and solves."""
    towers = {1: [4, 3, 2, 1], 2: [], 3: []}
    pairs = {v: tuple(sorted(k)) for k, v in hanoi.PAIRS.items()}
    for i in range(0, len(moves), 3):
        lift, pair, drop = moves[i:i + 3]
        assert (lift, drop) == ("l", "d")
        x, y = pairs[pair]
        if towers[x] and (not towers[y] or towers[x][-1] < towers[y][-1]):
            towers[y].append(towers[x].pop())
        else:
            towers[x].append(towers[y].pop())
    return towers[3] == [4, 3, 2, 1]


def test_hanoi_solution_and_detector():
    assert len(hanoi.solution(4)) == 45 and _legal(hanoi.solution(4))
    assert "".join(hanoi.solution(2)) == "ladlbdlcd"
    demo = hanoi.demonstrate(4, 0.5, np.random.default_rng(0))
    wrong = [s != t for s, t in zip(demo.symbols, hanoi.solution(4), strict=True)]
    assert 10 < sum(wrong) < 35
    # the thesis's confidences: N(0.85, 0.1) for a right symbol, N(0.15, 0.1) for a wrong one
    conf = np.array(demo.confidences)
    assert 0.1 < conf[wrong].mean() < 0.25 < 0.75 < conf[~np.array(wrong)].mean() < 0.95


def test_hanoi_demonstrations_follow_the_thesis_protocol():
    # every demonstration is ((LAD)(LBD)(LCD))^n cut short (section 4.4, Fig. 4.13(b))
    cycle = "ladlbdlcd" * 5
    assert [cycle.startswith("".join(hanoi.task(k))) for k in (2, 3, 4)] == [True] * 3
    assert len(hanoi.task(3)) == 21 and hanoi.task(4) == hanoi.solution(4)
    # Fig. 4.11's test statistics: 10 (low) and 12 (high) of 15 sequences hold errors,
    # 17 and 33 wrong symbols in all
    for level, (sequences, errors) in hanoi.TEST_ERRORS.items():
        tests = hanoi.four_disk_tests(15, level, np.random.default_rng(3))
        wrong = [sum(a != b for a, b in zip(t.symbols, hanoi.task(4), strict=True))
                 for t in tests]
        assert (sum(w > 0 for w in wrong), sum(wrong)) == (sequences, errors)
    people = hanoi.participants(count=2, repeats=1, seed=4)
    assert len({p.tests["H"][0].rows.tobytes() for p in people}) == 2


def test_balls_corruption_and_a_tiny_run():
    truth, reported = balls.corrupt(list("aabcc"), 1.0, np.random.default_rng(1))
    inserted = truth.count(None)
    substituted = sum(t is not None and t != r for t, r in zip(truth, reported, strict=True))
    assert inserted + substituted == 5 and len(reported) == 5 + inserted
    assert [t for t in truth if t is not None] == list("aabcc")
    (proposed, base) = balls.run(noises=(0.1,), trials=1, demos=4)
    assert (proposed.method, base.method) == ("proposed", "base")
    assert proposed.model_mdl == base.model_mdl > 0 and proposed.ratio > 0


def test_hanoi_and_pruning_tables():
    rows = hanoi.run(count=1, repeats=1)
    # the searches are deterministic: learning them in two processes changes nothing
    base = {"base": hanoi.METHODS["base"]}
    assert (hanoi.run(count=1, repeats=1, methods=base, jobs=2)
            == hanoi.run(count=1, repeats=1, methods=base))
    assert [r.scenario for r in rows] == [s for s in ("LL", "LH", "HL", "HH") for _ in range(3)]
    assert all(0 <= r.successes <= r.tests == 1 for r in rows)
    assert all(r.derives in (0, 1) for r in rows if r.method != "pure imitation")
    both = hanoi.combined([rows, rows])
    assert [(b.successes, b.tests, b.mdl) for b in both] == [
        (2 * r.successes, 2, r.mdl) for r in rows]
    (row,) = pruning.run(taus=(0.05,), count=1, repeats=1)
    assert row.tests == 2 and row.seconds > 0 and 0 <= row.derives <= row.grammars == 1
    # the Hanoi learner (top symbols) on all four demonstrations of this seed (2 and 3
    # disks per level, two with an error): its grammar describes them and cannot derive
    # the 4-disk sequence, so every test fails (docs/induction.md, the pruning study)
    (row,) = pruning.run(taus=(0.05,), count=1, repeats=1, settings=hanoi.PREVIOUS["proposed"],
                          seed=1)
    assert (row.successes, row.derives) == (0, 0)


def test_experiment_command_prints_and_plots(tmp_path, capsys):
    assert main(["experiment", "balls", "--trials", "1", "--demos", "4", "--noises", "0.1",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "proposed" in out and "base" in out and (tmp_path / "balls.png").stat().st_size
    assert main(["experiment", "balls", "--noises", "0.1,x"]) == 2
    assert "expected numbers" in capsys.readouterr().err
