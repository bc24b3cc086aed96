"""The results of `stare.parsing.viterbi.search.viterbi_parse`: the derivation tree and its scores.

Kept apart from the chart so that code reading results needs none of the parser.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ParseTree", "ViterbiResult"]


@dataclass(frozen=True, eq=False)
class ParseTree:
    """A node of a derivation tree covering steps ``start .. end - 1``.

    Inner nodes are nonterminals; leaves are terminals. A step explained by
    the wildcard is a ``SKIP`` node whose single child is the terminal it
    stands for, so ``leaves()`` always lists one terminal per step.
    Equality, hashing and ``repr`` are iterative, so trees thousands of levels
    deep (left-recursive grammars on long inputs) are safe to compare.
    """

    symbol: str
    start: int
    end: int
    children: tuple[ParseTree, ...] = ()

    def _walk(self):
        """Pre-order traversal without recursion."""
        stack = [self]
        while stack:
            node = stack.pop()
            yield node
            stack.extend(reversed(node.children))

    def leaves(self) -> list[str]:
        """The terminal at each step, in order."""
        return [node.symbol for node in self._walk() if not node.children]

    def pretty(self) -> str:
        """Indented text, one node per line: ``symbol [start:end]``."""
        lines = []
        stack = [(self, 0)]
        while stack:
            node, depth = stack.pop()
            lines.append(f"{'  ' * depth}{node.symbol} [{node.start}:{node.end}]")
            stack.extend((child, depth + 1) for child in reversed(node.children))
        return "\n".join(lines)

    def bracketed(self) -> str:
        """The tree as ``(S (A a b) c)``; leaves appear bare."""
        out: list[str] = []
        stack: list[ParseTree | str] = [self]
        while stack:
            node = stack.pop()
            if isinstance(node, str):
                out.append(node)
            elif not node.children:
                out.append(node.symbol)
            else:
                out.append(f"({node.symbol}")
                stack.append(")")
                for child in reversed(node.children):
                    stack.append(child)
                    stack.append(" ")
        return "".join(out)

    def size(self) -> int:
        """Number of nodes."""
        return sum(1 for _ in self._walk())

    def __eq__(self, other):
        if not isinstance(other, ParseTree):
            return NotImplemented
        stack = [(self, other)]
        while stack:
            a, b = stack.pop()
            if a is b:
                continue
            if (a.symbol, a.start, a.end, len(a.children)) != (
                b.symbol, b.start, b.end, len(b.children)
            ):
                return False
            stack.extend(zip(a.children, b.children, strict=True))
        return True

    def __hash__(self):
        return hash(tuple((n.symbol, n.start, n.end, len(n.children)) for n in self._walk()))

    def __repr__(self):
        if self.size() <= 200:
            return f"ParseTree({self.bracketed()!r})"
        return (f"ParseTree({self.symbol!r}, {self.start}, {self.end}, "
                f"<{len(self.children)} children, {self.size()} nodes>)")


@dataclass(frozen=True)
class ViterbiResult:
    """The best derivation of the whole observation sequence.

    ``log_probability`` is the natural log of the derivation's probability
    times its observation likelihoods (``-inf`` and ``tree is None`` when no
    derivation exists). ``symbols[t]`` is the terminal the derivation puts at
    step t (for a SKIP leaf: the argmax terminal of ``L[t]``) and
    ``skipped[t]`` says whether step t was explained by SKIP.
    """

    log_probability: float
    tree: ParseTree | None
    symbols: tuple[str, ...]
    skipped: tuple[bool, ...]
