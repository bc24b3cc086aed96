"""``mmia-thesis``: MMIA with the thesis's own MI estimate (section 6.2), for the thesis's
protocol beside the project's exact ``mmia``.

The policy is eq. 6.12 as before, the ``budget`` tracks with the largest MI, but the
numbers it ranks must come from beliefs that compute the thesis's plug-in estimate
(`stare.belief.thesis`: the parsers stepped with the expected observation, the maximum
forward probability): it says so in ``information = "thesis"``, which the evaluation
reads to configure the parsers (`stare.loop.parser.ParserHandler`'s ``information``). It
ranks by H(E | o) - H'_thesis, which may be negative, rather than by the MI field, which
is clipped at 0, so the order among tracks that a look is expected to confuse is kept.
"""

from __future__ import annotations

from stare.attention.policies import MmiaPolicy, Score


class ThesisMmiaPolicy(MmiaPolicy):
    """Top-``budget`` by the thesis's MI, H(E | o) - H'_thesis (no phase weight)."""

    name, tag = "mmia-thesis", "max-mi-thesis"
    information = "thesis"

    def __init__(self) -> None:
        super().__init__(0.0)

    def _rate(self, c, step):
        return Score(c.track_id, c.entropy_bits - c.expected_entropy_bits,
                     c.mutual_information_bits, c.expected_entropy_bits, c.entropy_bits)

    def __repr__(self) -> str:
        return "ThesisMmiaPolicy()"
