"""Exceptions raised by tablesim on bad input.

Every message says what was expected and what was found, so a user can fix the input without reading code.
"""

from __future__ import annotations

import inspect


class TablesimError(Exception):
    """Base class of every error tablesim raises on purpose."""


class ConfigError(TablesimError, ValueError):
    """A preset, option or argument is unknown or out of range."""


class DepthUnitsError(ConfigError):
    """A depth image is not in metres (an integer millimetre image, or values beyond the camera's far plane)."""


class AssetError(TablesimError):
    """A mesh, scene or robot file is missing or broken."""


class LayoutError(TablesimError):
    """No valid object layout could be sampled (e.g. more objects than the table can hold)."""


class DatasetError(TablesimError):
    """A dataset file is missing, truncated, corrupt or inconsistent."""


class MissingExtraError(TablesimError, ImportError):
    """An optional extra the chosen option needs is not installed (the message gives the install command)."""


class RenderError(TablesimError):
    """The renderer could not start (no GL backend) or was given inconsistent input."""


class AppearanceWarning(UserWarning):
    """An object's own appearance could not be used (a missing texture file): it is drawn in its hue instead."""


def unknown(kind: str, name: object, valid) -> ConfigError:
    """Build the error for an unknown name: ``unknown('class', 'mug', names)``."""
    return ConfigError(f"unknown {kind} {name!r}; expected one of: {', '.join(sorted(map(str, valid)))}")


def construct(cls, what: str, kwargs: dict):
    """``cls(**kwargs)``, with unknown keyword options reported with the valid ones (``what`` names the choice,
    e.g. ``"task 'pick'"``)."""
    valid = [n for n in inspect.signature(cls).parameters if n != "name"]
    bad = sorted(set(kwargs) - set(valid))
    if bad:
        raise ConfigError(f"unknown options {bad} for {what}; expected some of: {', '.join(valid)}")
    return cls(**kwargs)
