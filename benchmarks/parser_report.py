"""The parser benchmark's text report (`benchmarks.bench_parser`): the step-time table,
the growth check, and the grammar-size, long-input and beam rows of the modules beside it."""

from __future__ import annotations

from benchmarks import beam_error, grammar_size, parser_long
from benchmarks.parser_cases import GROWTH_TARGET


def _us(x: float) -> str:
    return f"{x:,.1f}"


def _table(rows: list[list[str]], right: set[int]) -> list[str]:
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = []
    for k, row in enumerate(rows):
        cells = [cell.rjust(w) if i in right else cell.ljust(w)
                 for i, (cell, w) in enumerate(zip(row, widths, strict=True))]
        lines.append("  ".join(cells).rstrip())
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return lines


def format_report(report: dict) -> str:
    results = report["cases"]
    lines = [f"stare bench parser ({'quick, ' if report['quick'] else ''}"
             f"median of up to {report['repeat']} run(s) per case; python {report['python']}, "
             f"numpy {report['numpy']}, {report['cpus']} CPU(s))", ""]
    if results:
        lines += _step_table(report)
    if report.get("sizes"):
        lines += ([""] if results else []) + grammar_size.format_rows(report["sizes"])
    if report.get("long"):
        lines += ([""] if len(lines) > 2 else []) + parser_long.format_rows(report["long"])
    if report.get("beam"):
        lines += ([""] if len(lines) > 2 else []) + beam_error.format_rows(report["beam"])
    return "\n".join(lines)


def _step_table(report: dict) -> list[str]:
    results = report["cases"]
    rows = [["case", "steps", "µs/step", "µs@start", "µs@end", "states", "peak MB"]]
    for r in results:
        rows.append([
            r["case"],
            f"{r['steps']:,}" + ("*" if r["truncated"] else ""),
            _us(r["us_per_step"]), _us(r["us_start"]), _us(r["us_end"]),
            f"{r['states']:,}",
            f"{r['peak_mb']:.2f}" + ("+" if r["memory_steps"] < r["steps"] else ""),
        ])
    lines = _table(rows, right={1, 2, 3, 4, 5, 6})
    lines += [
        "",
        "µs/step: run time / steps; µs@start, µs@end: median step time over steps 51-150 and "
        "the last 100",
        "(inputs under 500 steps: w = steps/5 steps from step w/2 + 1, and the last w); "
        "states: in the last column;",
        "peak MB: tracemalloc peak of a separate untimed run.",
    ]
    if any(r["truncated"] for r in results):
        lines.append(f"* stopped at the time budget ({report['budget_s']:g} s per case, half for "
                     "the timed runs) before the planned steps; see planned_steps in --json.")
    if any(r["memory_steps"] < r["steps"] for r in results):
        lines.append("+ the memory run stopped at its half of the budget: peak over fewer steps.")

    if report["growth"]:
        lines += ["", f"Growth of the step time (target: end / start <= {GROWTH_TARGET:g}):"]
        rows = [["case", "start steps", "µs", "end steps", "µs", "ratio", ""]]
        for g in report["growth"]:
            rows.append([g["case"], "{:,}-{:,}".format(*g["start_window"]), _us(g["us_start"]),
                         "{:,}-{:,}".format(*g["end_window"]) + ("*" if g["truncated"] else ""),
                         _us(g["us_end"]),
                         "-" if g["ratio"] is None else f"{g['ratio']:.2f}",
                         "ok" if g["ok"] else "OVER"])
        lines += ["  " + line for line in _table(rows, right={1, 2, 3, 4, 5})]

    lines += ["", "Side by side with the C++ reference parser, both timed in one run: "
              "python -m benchmarks.cpp_reference --binary PATH (docs/parser.md)."]
    return lines
