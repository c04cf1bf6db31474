"""correspondence: functional-map shape correspondence with CPD and ICP baselines.

Pure numpy / scipy; importing it never imports MuJoCo.

>>> import correspondence as cr
>>> res = cr.match(cr.Mesh.load("source.obj"), cr.Mesh.load("target.obj"), method="fm")
>>> res.target_to_source  # (n_target,) source vertex of every target (file) vertex
"""

from correspondence.api import METHODS, match
from correspondence.baselines import CPDOptions, ICPOptions
from correspondence.descriptors import hks, wks
from correspondence.errors import (
    CorrespondenceError,
    DegenerateMeshError,
    DisconnectedMeshError,
    InvalidOptionError,
    MapFileError,
    MeshFormatError,
    MeshLoadError,
    MeshValidationError,
    NonManifoldMeshError,
)
from correspondence.fmap import FMapWeights
from correspondence.io import read_map
from correspondence.laplacian import Spectrum, cotangent_stiffness, lumped_mass, mesh_spectrum
from correspondence.mesh import MESH_FORMATS, WELD_TOL, Mesh, validate_mesh
from correspondence.metrics import (
    GeodesicOracle,
    bijectivity,
    coverage,
    geodesic_error,
    region_iou,
)
from correspondence.pipeline import FMOptions
from correspondence.result import Correspondence
from correspondence.spectrum_cache import SpectrumCache, configure_spectrum_cache, spectrum_cache

__all__ = [
    "MESH_FORMATS",
    "METHODS",
    "WELD_TOL",
    "CPDOptions",
    "Correspondence",
    "CorrespondenceError",
    "DegenerateMeshError",
    "DisconnectedMeshError",
    "FMOptions",
    "FMapWeights",
    "GeodesicOracle",
    "ICPOptions",
    "InvalidOptionError",
    "MapFileError",
    "Mesh",
    "MeshFormatError",
    "MeshLoadError",
    "MeshValidationError",
    "NonManifoldMeshError",
    "Spectrum",
    "SpectrumCache",
    "bijectivity",
    "configure_spectrum_cache",
    "cotangent_stiffness",
    "coverage",
    "geodesic_error",
    "hks",
    "lumped_mass",
    "match",
    "mesh_spectrum",
    "read_map",
    "region_iou",
    "spectrum_cache",
    "validate_mesh",
    "wks",
]
