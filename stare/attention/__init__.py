"""Attention policies: whose window the ePTZ camera observes at the next step (MMIA, MEA,
ALL, random, round-robin) and the thesis's MMIA variant (``mmia-thesis``).

Modules: `policies` (the policies and their registry), `thesis` (``mmia-thesis``,
registered here so that every import of the package knows it).

May import: numpy only; the policies read beliefs through their attributes.
"""

from stare.attention.policies import register_policy
from stare.attention.thesis import ThesisMmiaPolicy

register_policy(ThesisMmiaPolicy)
