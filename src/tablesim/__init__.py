"""tablesim: synthetic RGB-D tabletop data, a Gymnasium robot environment and an evaluated perception stack."""

from tablesim._gl import select_backend as _select_backend

_select_backend()

from tablesim.errors import (  # noqa: E402
    AssetError,
    ConfigError,
    DatasetError,
    LayoutError,
    RenderError,
    TablesimError,
)
from tablesim.version import __version__  # noqa: E402

__all__ = ["AssetError", "ConfigError", "DatasetError", "LayoutError", "RenderError", "TablesimError", "__version__"]

from tablesim._gym import register_envs_lazily as _register_envs_lazily  # noqa: E402

_register_envs_lazily()
