"""Client of the emulator's scene service (proto/neucf_scene.proto): put balls on the table."""
from .client import DEFAULT_SCENE_TARGET, SceneBall, SceneClient, SceneClientError, SceneSnapshot

__all__ = ["DEFAULT_SCENE_TARGET", "SceneBall", "SceneClient", "SceneClientError", "SceneSnapshot"]
