"""The learned RGB-D instance segmenter: network (``model``), data and targets (``data``), training (``train``),
checkpoint files (``checkpoint``). The segmenter interface lives in :mod:`tablesim.perception.learned`.

torch is imported by these modules only, so the rest of tablesim works without it.
"""
