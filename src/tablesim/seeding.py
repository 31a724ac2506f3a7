"""The one rule for randomness: every random choice comes from a ``numpy.random.Generator``.

A sample's generator is seeded from ``(seed, sample_index)`` alone, so the same seed gives the same bytes
whatever the number of workers and whichever worker draws the sample.
"""

from __future__ import annotations

import numpy as np


def sample_rng(seed: int, index: int) -> np.random.Generator:
    """Generator for sample ``index`` of a run seeded with ``seed`` (both non-negative ints)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(index)]))
