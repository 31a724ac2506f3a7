"""Gymnasium environments of tablesim, registered by string entry points.

``register_envs()`` adds ``tablesim/TableTop-v0`` (preset ``thesis``, a table) and ``tablesim/Shelf-v0``
(preset ``shelf``) to Gymnasium's registry; it imports neither MuJoCo nor the environment module, so
registering is cheap and ``gymnasium.make`` loads the simulator only when an env is made. Importing this
package registers them too, so ``gymnasium.make("tablesim.envs:tablesim/TableTop-v0")`` works in a fresh
process (e.g. an ``AsyncVectorEnv`` worker; start those with ``context="spawn"``: never fork a process
that already holds a GL context).

    import gymnasium, tablesim.envs
    env = gymnasium.make("tablesim/TableTop-v0", obs_mode="rgbd", control_mode="ee_delta", task="pick")

``PerceptionWrapper`` (``tablesim.envs.perception_wrapper``: perceived poses in every observation) and
``RecordEpisodes`` (``tablesim.envs.record``: episodes to HDF5, needs h5py) are imported on first use, like the
env module. Keyboard teleoperation on ``ee_delta`` (``tablesim teleop``) lives in ``tablesim.envs.teleop``.
"""

from __future__ import annotations

ENTRY_POINT = "tablesim.envs.tabletop:TableTopEnv"
ENV_IDS = {
    "tablesim/TableTop-v0": {"preset": "thesis"},
    "tablesim/Shelf-v0": {"preset": "shelf"},
}


def register_envs() -> list[str]:
    """Register the tablesim env ids with Gymnasium (ids already registered are skipped); returns the ids."""
    from gymnasium.envs.registration import register, registry

    for env_id, kwargs in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=ENTRY_POINT, kwargs=dict(kwargs))
    return list(ENV_IDS)


register_envs()

__all__ = ["ENV_IDS", "PerceptionWrapper", "RecordEpisodes", "register_envs"]


def __getattr__(name: str):
    if name == "PerceptionWrapper":
        from tablesim.envs.perception_wrapper import PerceptionWrapper

        return PerceptionWrapper
    if name == "RecordEpisodes":
        from tablesim.envs.record import RecordEpisodes

        return RecordEpisodes
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
