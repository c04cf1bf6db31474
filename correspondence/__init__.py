"""correspondence: functional-map shape correspondence with CPD and ICP baselines.

Pure numpy / scipy; importing it never imports MuJoCo.
"""

from correspondence.errors import (
    CorrespondenceError,
    DegenerateMeshError,
    DisconnectedMeshError,
    InvalidOptionError,
    MeshFormatError,
    MeshLoadError,
    MeshValidationError,
    NonManifoldMeshError,
)
from correspondence.mesh import MESH_FORMATS, Mesh, validate_mesh

__all__ = [
    "MESH_FORMATS",
    "CorrespondenceError",
    "DegenerateMeshError",
    "DisconnectedMeshError",
    "InvalidOptionError",
    "Mesh",
    "MeshFormatError",
    "MeshLoadError",
    "MeshValidationError",
    "NonManifoldMeshError",
    "validate_mesh",
]
