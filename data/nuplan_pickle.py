"""Read pickles that NAVSIM and nuPlan write (metric caches) with neither installed, running no code.

A `metric_cache.pkl` pickles NAVSIM and nuPlan objects; `pickle.load` would import those packages
and call whatever globals the file names. Here each class a metric cache holds is replaced by an
inert `Record` that keeps only the arguments and the state the file hands it; every other global is
refused by its module and name before anything runs. numpy, shapely and pathlib are allowed only for
the functions their own pickles use (rebuilding arrays and scalars, geometry from WKB, pure paths).
The classes are those of navsim v1.1 and v2.2 with nuplan-devkit v1.2 (github.com/autonomousvision/navsim,
`navsim/planning/metric_caching/metric_cache.py`).
"""

from __future__ import annotations

import io
import lzma
import pickle
from functools import cache
from pathlib import PurePosixPath, PureWindowsPath

import numpy as np
import shapely

_NAVSIM = "navsim.planning.simulation.planner.pdm_planner"
_ACTOR = "nuplan.common.actor_state"
RECORD_CLASSES = frozenset(
    {
        ("navsim.planning.metric_caching.metric_cache", "MetricCache"),
        ("navsim.planning.metric_caching.metric_cache", "MapParameters"),
        ("navsim.common.dataclasses", "Trajectory"),
        ("navsim.common.enums", "SceneFrameType"),
        (f"{_NAVSIM}.observation.pdm_observation", "PDMObservation"),
        (f"{_NAVSIM}.observation.pdm_occupancy_map", "PDMOccupancyMap"),
        (f"{_NAVSIM}.observation.pdm_occupancy_map", "PDMDrivableMap"),
        (f"{_NAVSIM}.utils.pdm_path", "PDMPath"),
        (f"{_ACTOR}.ego_state", "EgoState"),
        (f"{_ACTOR}.car_footprint", "CarFootprint"),
        (f"{_ACTOR}.dynamic_car_state", "DynamicCarState"),
        (f"{_ACTOR}.vehicle_parameters", "VehicleParameters"),
        (f"{_ACTOR}.state_representation", "StateSE2"),
        (f"{_ACTOR}.state_representation", "StateVector2D"),
        (f"{_ACTOR}.state_representation", "TimePoint"),
        (f"{_ACTOR}.oriented_box", "OrientedBox"),
        (f"{_ACTOR}.agent", "Agent"),
        (f"{_ACTOR}.static_object", "StaticObject"),
        (f"{_ACTOR}.scene_object", "SceneObjectMetadata"),
        (f"{_ACTOR}.tracked_objects", "TrackedObjects"),
        (f"{_ACTOR}.tracked_objects_types", "TrackedObjectType"),
        ("nuplan.common.maps.maps_datatypes", "SemanticMapLayer"),
        ("nuplan.planning.simulation.observation.observation_type", "DetectionsTracks"),
        ("nuplan.planning.simulation.trajectory.interpolated_trajectory", "InterpolatedTrajectory"),
        ("nuplan.planning.simulation.trajectory.trajectory_sampling", "TrajectorySampling"),
    }
)
"""Every NAVSIM / nuPlan class a v1.1 or v2.2 metric cache references (found by walking the opcodes of
caches NAVSIM wrote)."""

_NUMPY = {
    ("numpy", "dtype"): np.dtype,
    ("numpy", "ndarray"): np.ndarray,
}
for _module in ("numpy.core", "numpy._core"):  # numpy 1.x writes numpy.core.*, numpy 2 numpy._core.*
    _NUMPY[(f"{_module}.multiarray", "_reconstruct")] = np._core.multiarray._reconstruct
    _NUMPY[(f"{_module}.multiarray", "scalar")] = np._core.multiarray.scalar
    _NUMPY[(f"{_module}.numeric", "_frombuffer")] = np._core.numeric._frombuffer
ALLOWED_FUNCTIONS = {
    **_NUMPY,
    ("shapely.io", "from_wkb"): shapely.from_wkb,
    ("shapely.wkb", "loads"): shapely.from_wkb,
    ("pathlib", "PosixPath"): PurePosixPath,
    ("pathlib", "PurePosixPath"): PurePosixPath,
    ("pathlib", "WindowsPath"): PureWindowsPath,
    ("pathlib", "PureWindowsPath"): PureWindowsPath,
}
"""The other globals a metric cache may name, each mapped to what rebuilds it without side effects (the
numpy 1.x names to numpy 2's, so old caches load without numpy's deprecation warning; a path stays a
pure path: nothing touches the file system)."""


ARGS = "\0args"  # where a record keeps its constructor arguments, a key no attribute name can be


class Record:
    """An object of a NAVSIM / nuPlan class as the pickle describes it: `cls` ("module.Name"), the
    constructor `args`, and the `fields` its state set (attribute and slot values, merged). Records
    are plain objects, so pickle's own C code fills them: the state goes into `fields` as is."""

    CLASS = "?"  # set on each subclass: the NAVSIM / nuPlan class it stands for

    def __init__(self, *args):
        self.__dict__[ARGS] = args

    @property
    def cls(self) -> str:
        return type(self).CLASS

    @property
    def fields(self) -> dict:
        return self.__dict__

    @property
    def args(self) -> tuple:
        return self.__dict__.get(ARGS, ())

    @property
    def name(self) -> str:
        return type(self).__qualname__

    def field_names(self) -> set[str]:
        return set(self.__dict__) - {ARGS}

    def __repr__(self) -> str:
        return f"Record({self.cls}, {len(self.args)} args, fields {sorted(self.field_names())})"


def record(cls: str, *args) -> Record:
    """A record of class `cls` built from constructor arguments (what a REDUCE opcode makes)."""
    return _record_class(*cls.rsplit(".", 1))(*args)


@cache
def _record_class(module: str, name: str) -> type:
    """The `Record` subclass standing for one class: `cls(*args)` (REDUCE) and `cls.__new__(cls)`
    (NEWOBJ) both give one, and pickle's BUILD fills its `__dict__` (slot states through setattr)."""
    return type(name, (Record,), {"CLASS": f"{module}.{name}", "__module__": __name__, "__qualname__": name})


class RestrictedUnpickler(pickle.Unpickler):
    """Rebuilds only `RECORD_CLASSES` (as `Record`s) and `ALLOWED_FUNCTIONS`; any other global is
    refused, by module and name, before it is imported."""

    def find_class(self, module: str, name: str):
        if (module, name) in RECORD_CLASSES:
            return _record_class(module, name)
        if (module, name) in ALLOWED_FUNCTIONS:
            return ALLOWED_FUNCTIONS[(module, name)]
        raise pickle.UnpicklingError(f"global {module}.{name} is not allowed in a NAVSIM metric cache")

    def persistent_load(self, pid):
        raise pickle.UnpicklingError("persistent ids are not allowed in a NAVSIM metric cache")


MAX_PICKLE_BYTES = 1 << 30
"""A metric cache unpacks to well under a megabyte; a stream that would unpack past 1 GiB is refused."""


class NuplanPickleError(ValueError):
    """A pickle that is not a readable NAVSIM file; the message says why (the caller adds the file)."""


def load_lzma_pickle(data: bytes):
    """The object tree of an lzma-compressed pickle (`metric_cache.pkl`), with `Record`s for NAVSIM and
    nuPlan objects; `NuplanPickleError` for a truncated file, a refused global or a broken stream."""
    decompressor = lzma.LZMADecompressor()
    try:
        raw = decompressor.decompress(data, max_length=MAX_PICKLE_BYTES)
    except lzma.LZMAError as error:
        raise NuplanPickleError(f"not an lzma (.xz) stream ({error})") from None
    if not decompressor.eof:
        if len(raw) >= MAX_PICKLE_BYTES:
            raise NuplanPickleError(f"unpacks to more than {MAX_PICKLE_BYTES} bytes")
        raise NuplanPickleError("truncated lzma stream (the file ends early)")
    try:
        return RestrictedUnpickler(io.BytesIO(raw)).load()
    except pickle.UnpicklingError as error:
        raise NuplanPickleError(f"refused or corrupt pickle ({error})") from None
    except (EOFError, ValueError, TypeError, AttributeError, IndexError, KeyError, MemoryError) as error:
        raise NuplanPickleError(f"truncated or corrupt pickle ({type(error).__name__}: {error})") from None
    except shapely.errors.ShapelyError as error:
        raise NuplanPickleError(f"corrupt geometry ({error})") from None
