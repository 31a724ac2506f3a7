"""The one rule for randomness: every random choice comes from a ``numpy.random.Generator``.

A sample's generator is seeded from ``(seed, sample_index)`` alone, so the same seed gives the same bytes
whatever the number of workers and whichever worker draws the sample.

Every stream is named by its purpose: ``stream(seed, *ids, purpose=...)`` seeds
``SeedSequence([seed, *ids, salt])`` with the purpose's salt from :data:`STREAMS` (no salt where it is None), so
two purposes drawn for the same ids are independent. The salts are the numbers the code used before the streams
had names, so the bytes stay the same:

=======================  ====  ==========================  ===============================================
purpose                  salt  ids                         draws
=======================  ====  ==========================  ===============================================
``scene``                --    sample index                the scene of a generated sample (``sample_rng``)
``depth_noise``          1     sample index                the sensor noise of a generated sample
``evaluation``           --    image id                    evaluate's test-time noise, augmentation and
                                                           segmenter of one image; the tracking pipeline's
                                                           first frame
``track_motion``         3     image id                    the object and arm motion of a tracked replay
``track_depth_noise``    7     image id, frame             the sensor noise of one tracked frame
``train_augment``        --    epoch, image                the training augmentation of one image
``crop_jitter``          7     epoch, image                the classifier's crop jitter of one image
``crop_order``           11    epoch                       the classifier's batch order of one epoch
``network_crop_jitter``  13    epoch, image, instance      the jitter of one of the network's own instances
``camera_view``          19    sample index                the camera of one view of a multi-view layout
``env_points``           17    (the env's scene seed)      the pixels of an episode's point-cloud observations
``train_view``           23    epoch, image                the window and scale a zoom network is trained on
=======================  ====  ==========================  ===============================================

Purposes without a salt share the layout ``[seed, *ids]``: ``evaluation`` of image id ``i + 1`` is the same
stream as ``scene`` of sample ``i`` (image ids count from 1) under the same seed, as before the names had
streams; giving them salts would change the recorded bytes and numbers.
"""

from __future__ import annotations

import numpy as np

from tablesim.errors import ConfigError, unknown

#: purpose -> the salt appended to ``[seed, *ids]`` (None: nothing appended); see the module docstring.
STREAMS: dict[str, int | None] = {
    "scene": None,
    "depth_noise": 1,
    "evaluation": None,
    "track_motion": 3,
    "track_depth_noise": 7,
    "train_augment": None,
    "crop_jitter": 7,
    "crop_order": 11,
    "network_crop_jitter": 13,
    "camera_view": 19,
    "env_points": 17,
    "train_view": 23,
}


def stream(seed: int, *ids: int, purpose: str) -> np.random.Generator:
    """The generator of ``purpose`` (a key of :data:`STREAMS`) for ``ids`` in a run seeded with ``seed``
    (all non-negative ints)."""
    if purpose not in STREAMS:
        raise unknown("random stream purpose", purpose, STREAMS)
    salt = STREAMS[purpose]
    entropy = [int(seed), *(int(i) for i in ids)] + ([] if salt is None else [salt])
    return np.random.default_rng(np.random.SeedSequence(entropy))


def sample_rng(seed: int, index: int) -> np.random.Generator:
    """Generator for the scene of sample ``index`` of a run seeded with ``seed`` (both non-negative ints)."""
    return stream(seed, index, purpose="scene")


def check_rng(rng) -> np.random.Generator:
    """``rng`` itself if it is a ``numpy.random.Generator``, else ConfigError: randomness is always passed in."""
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(f"rng must be a numpy.random.Generator; got {type(rng).__name__}")
    return rng
