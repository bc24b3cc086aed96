"""Attention policies: whose window the ePTZ camera observes at the next step (MMIA, MEA,
ALL, random, round-robin, revisit), the thesis's MMIA variant (``mmia-thesis``) and MMIA
whose new tracks wait for a belief (``mmia-wait``).

Modules: `policies` (the policies and their registry), `thesis` (``mmia-thesis``,
registered here so that every import of the package knows it), `wait` (``mmia-wait``,
registered likewise).

May import: numpy only; the policies read beliefs through their attributes.
"""

from stare.attention.policies import register_policy
from stare.attention.thesis import ThesisMmiaPolicy
from stare.attention.wait import WaitMmiaPolicy

register_policy(ThesisMmiaPolicy)
register_policy(WaitMmiaPolicy)
