"""The one seed scheme: every random stream is keyed by a tuple of integers through numpy's
``SeedSequence``, so a stream depends only on its key, never on what ran before it.

- ``stream(*key)``: a ``numpy.random.Generator`` for the key.
- ``derive_seed(*key)``: a simulator seed (31 bits, as ``simulate_pour`` takes) for the key.

Who uses which key (the trailing tag keeps streams of different purposes apart):

- dataset trial ``i`` of a set with seed ``s``: ``stream(s, i)`` draws the parameters, then the
  trial's simulator seed (the order that made the shipped sets);
- a retry pour in the evaluation harness: ``derive_seed(trial, seed, attempt, RETRY_TAG)`` and the
  policy's generator ``stream(seed, trial, attempt)``;
- benchmark scripts (oracle ablation, replications): ``derive_seed(..., tag)`` with their own tags.
"""

from __future__ import annotations

from typing import Final

import numpy as np

RETRY_TAG: Final = 31
"""Tag of the evaluation harness's retry pours."""


def stream(*key: int) -> np.random.Generator:
    """A generator that depends only on ``key`` (non-negative integers)."""
    return np.random.default_rng(np.random.SeedSequence([int(k) for k in key]))


def derive_seed(*key: int) -> int:
    """A simulator seed in [0, 2**31) that depends only on ``key`` (non-negative integers)."""
    return int(np.random.SeedSequence([int(k) for k in key]).generate_state(1)[0] >> 1)
