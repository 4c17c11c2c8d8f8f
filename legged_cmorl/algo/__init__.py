"""Algorithms that train a preference-conditioned policy on any env of the batched-env contract.

Nothing here knows about legged robots: `comoga.aggregate` is the per-preference step, `modules` the networks."""
