"""Attention policies: whose window the ePTZ camera observes at the next step (MMIA, MEA,
ALL, random, round-robin, revisit), the thesis's MMIA variant (``mmia-thesis``), MMIA
whose new tracks wait for a belief (``mmia-wait``) and MMIA plus a learnt hazard of the
discriminative action (``hazard``), MMIA that puts off a look whose discriminative
action is still ahead (``ahead``), and MMIA plus both the hazard and the revisit index
(``hazard-revisit``).

Modules: `policies` (the policies and their registry), `thesis` (``mmia-thesis``,
registered here so that every import of the package knows it), `wait` (``mmia-wait``,
registered likewise), `hazard` (``hazard``, its trained model in `hazard_model`),
`ahead` (``ahead``, its terminal chain in `ahead_model`), `hazard_revisit`
(``hazard-revisit``).

May import: numpy only; the policies read beliefs through their attributes.
"""

from stare.attention.ahead import AheadPolicy
from stare.attention.hazard import HazardPolicy
from stare.attention.hazard_revisit import HazardRevisitPolicy
from stare.attention.policies import register_policy
from stare.attention.thesis import ThesisMmiaPolicy
from stare.attention.wait import WaitMmiaPolicy

register_policy(ThesisMmiaPolicy)
register_policy(WaitMmiaPolicy)
register_policy(HazardPolicy)
register_policy(AheadPolicy)
register_policy(HazardRevisitPolicy)
