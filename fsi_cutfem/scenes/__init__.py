"""Scene files (TOML): one file describes one simulation and is validated before computing.

See :mod:`fsi_cutfem.scenes.schema` and ``scenes/README.md`` for the keys.
"""

from fsi_cutfem.scenes.schema import (CROSS_CHECKS, SCHEMA, SCHEMA_DOC, Field, SceneError,
                                      Table, apply_overrides, load_scene, validate_scene)

__all__ = ["CROSS_CHECKS", "SCHEMA", "SCHEMA_DOC", "Field", "SceneError", "Table",
           "apply_overrides", "load_scene", "validate_scene"]
