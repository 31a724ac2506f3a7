"""tablesim: synthetic RGB-D tabletop data, a Gymnasium robot environment and an evaluated perception stack."""

from tablesim._gl import select_backend as _select_backend

_select_backend()

__version__ = "0.1.0"

from tablesim.errors import (  # noqa: E402
    AssetError,
    ConfigError,
    DatasetError,
    LayoutError,
    RenderError,
    TablesimError,
)

__all__ = ["AssetError", "ConfigError", "DatasetError", "LayoutError", "RenderError", "TablesimError", "__version__"]

from tablesim.envs import register_envs as _register_envs  # noqa: E402

_register_envs()
