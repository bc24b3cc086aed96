"""Attention policies: whose window the ePTZ camera observes at the next step (MMIA, MEA,
ALL, random, round-robin).

Modules: `policies`.

May import: numpy only; the policies read beliefs through their attributes.
"""
