"""nuPlan maps (`$NUPLAN_MAPS_ROOT/<location>/<version>/map.gpkg`) read with pyogrio + shapely, cut
into the `MapData` a scene carries, as NAVSIM's map API would answer it
(nuPlan's `nuplan/common/maps/nuplan_map/nuplan_map.py`).

Ids are the tables' fids as strings; lanes and lane connectors share one id space, roadblocks and
roadblock connectors another. Lane connectors get their polygon from
`gen_lane_connectors_scaled_width_polygons`, every lane its centreline from `baseline_paths` (the
line's own vertices, NAVSIM's `discrete_path`). Links follow the devkit: a connector's
`exit_lane_fid` is its predecessor, `entry_lane_fid` its successor.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import shapely

from navplan.data.scene import Area, Lane, MapData, Roadblock, SceneError, without_repeated_points

MAP_VERSION = "nuplan-maps-v1.0"
LOCATION_ALIASES = {"las_vegas": "us-nv-las-vegas-strip"}
SCENE_MAP_RADIUS = 200.0  # m: objects kept per scene (NAVSIM's drivable map needs 100 m; the route graph more)
LAYERS = (
    "lanes_polygons",
    "lane_groups_polygons",
    "lane_connectors",
    "gen_lane_connectors_scaled_width_polygons",
    "lane_group_connectors",
    "baseline_paths",
    "intersections",
    "carpark_areas",
)


class NuPlanMapError(SceneError):
    """A nuPlan map root, file or layer is missing or malformed; the message names it."""


@dataclass(frozen=True)
class Layer:
    fids: list[str]
    geometry: np.ndarray  # [N] shapely geometries
    columns: dict[str, np.ndarray]

    def column(self, name: str) -> np.ndarray:
        return self.columns[name]


def map_root_from_env(map_root: str | os.PathLike | None = None) -> Path:
    root = map_root or os.environ.get("NUPLAN_MAPS_ROOT")
    if not root:
        raise NuPlanMapError("no nuPlan map root: pass map_root or set NUPLAN_MAPS_ROOT")
    return Path(root)


def gpkg_path(map_root: Path, location: str, map_version: str = MAP_VERSION) -> Path:
    location = LOCATION_ALIASES.get(location, location).removesuffix(".gpkg")
    meta = map_root / f"{map_version}.json"
    try:
        versions = json.loads(meta.read_text())
    except FileNotFoundError:
        raise NuPlanMapError(f"{meta}: no such map metadata file (is NUPLAN_MAPS_ROOT right?)") from None
    except json.JSONDecodeError as error:
        raise NuPlanMapError(f"{meta}: not valid JSON ({error})") from None
    if location not in versions:
        raise NuPlanMapError(f"{meta}: no map location {location!r}; known: {sorted(versions)}")
    path = map_root / location / versions[location]["version"] / "map.gpkg"
    if not path.exists():
        raise NuPlanMapError(f"{path}: missing map file for {location!r}")
    return path


class NuPlanMap:
    """The vector layers of one map file, loaded once."""

    def __init__(self, path: Path):
        import pyogrio

        self.path = Path(path)
        try:
            available = {name for name, _ in pyogrio.list_layers(self.path)}
            _, meta = pyogrio.read_arrow(self.path, layer="meta", read_geometry=False)
        except Exception as error:  # GDAL raises DataSourceError / DataLayerError
            raise NuPlanMapError(f"{self.path}: not a readable nuPlan GeoPackage ({error})") from None
        keys = meta.column("key").to_pylist()
        values = meta.column("value").to_pylist()
        self.crs = dict(zip(keys, values, strict=False)).get("projectedCoordSystem")
        missing = [name for name in LAYERS if name not in available]
        if missing:
            raise NuPlanMapError(f"{self.path}: missing layers {missing}")
        self.layers = {name: self._read(pyogrio, name) for name in LAYERS}

    def _read(self, pyogrio, name: str) -> Layer:
        try:
            info, table = pyogrio.read_arrow(self.path, layer=name, return_fids=True)
        except Exception as error:
            raise NuPlanMapError(f"{self.path}: layer {name!r} unreadable ({error})") from None
        geometry_name = info.get("geometry_name") or "wkb_geometry"
        geometry = shapely.from_wkb(np.asarray(table.column(geometry_name).to_pylist(), dtype=object))
        crs = info.get("crs")
        if crs and self.crs and crs.upper() != self.crs.upper():
            geometry = _reproject(geometry, crs, self.crs)
        fid_name = next(c for c in table.column_names if c.upper() in ("OGC_FID", "FID"))
        fids = [str(int(f)) for f in table.column(fid_name).to_pylist()]
        columns = {
            c: np.asarray(table.column(c).to_pylist(), dtype=object)
            for c in table.column_names
            if c not in (geometry_name, fid_name)
        }
        return Layer(fids, geometry, columns)

    def scene_map(self, center_xy: np.ndarray, route_ids: list[str], radius: float = SCENE_MAP_RADIUS) -> MapData:
        """Objects whose geometry meets the square [x +- r] x [y +- r], plus the route's roadblocks."""
        patch = shapely.box(center_xy[0] - radius, center_xy[1] - radius, center_xy[0] + radius, center_xy[1] + radius)
        L = self.layers
        route = set(route_ids)

        def near(layer: Layer) -> list[int]:
            hit = shapely.intersects(layer.geometry, patch) if len(layer.fids) else np.zeros(0, bool)
            return [i for i, fid in enumerate(layer.fids) if hit[i] or fid in route]

        block_rows, connector_rows = near(L["lane_groups_polygons"]), near(L["lane_group_connectors"])
        blocks = {L["lane_groups_polygons"].fids[i] for i in block_rows}
        block_connectors = {L["lane_group_connectors"].fids[i] for i in connector_rows}
        lanes_layer, conn_layer = L["lanes_polygons"], L["lane_connectors"]
        lane_rows = [i for i, g in enumerate(lanes_layer.column("lane_group_fid")) if _id(g) in blocks]
        conn_rows = [
            i for i, g in enumerate(conn_layer.column("lane_group_connector_fid")) if _id(g) in block_connectors
        ]
        lane_ids = {lanes_layer.fids[i] for i in lane_rows} | {conn_layer.fids[i] for i in conn_rows}
        baselines = self._baselines()
        conn_polygons = {
            _id(f): g
            for f, g in zip(
                L["gen_lane_connectors_scaled_width_polygons"].column("lane_connector_fid"),
                L["gen_lane_connectors_scaled_width_polygons"].geometry,
                strict=False,
            )
        }
        exits, entries = conn_layer.column("exit_lane_fid"), conn_layer.column("entry_lane_fid")
        lanes = []
        for i in lane_rows:
            fid = lanes_layer.fids[i]
            incoming = tuple(
                conn_layer.fids[k]
                for k in range(len(conn_layer.fids))
                if _id(entries[k]) == fid and conn_layer.fids[k] in lane_ids
            )
            outgoing = tuple(
                conn_layer.fids[k]
                for k in range(len(conn_layer.fids))
                if _id(exits[k]) == fid and conn_layer.fids[k] in lane_ids
            )
            lanes.append(
                Lane(
                    fid,
                    _id(lanes_layer.column("lane_group_fid")[i]),
                    _ring(lanes_layer.geometry[i]),
                    self._baseline(baselines, "lane", fid),
                    _speed(lanes_layer.column("speed_limit_mps")[i]),
                    incoming,
                    outgoing,
                    False,
                )
            )
        for i in conn_rows:
            fid = conn_layer.fids[i]
            if fid not in conn_polygons:
                raise NuPlanMapError(
                    f"{self.path}: lane connector {fid} has no row in gen_lane_connectors_scaled_width_polygons"
                )
            lanes.append(
                Lane(
                    fid,
                    _id(conn_layer.column("lane_group_connector_fid")[i]),
                    _ring(conn_polygons[fid]),
                    self._baseline(baselines, "connector", fid),
                    _speed(conn_layer.column("speed_limit_mps")[i]),
                    tuple(x for x in (_id(exits[i]),) if x in lane_ids),
                    tuple(x for x in (_id(entries[i]),) if x in lane_ids),
                    True,
                )
            )
        lanes_by_block: dict[str, list[str]] = {}
        for lane in lanes:
            lanes_by_block.setdefault(lane.roadblock_id, []).append(lane.id)
        gc = L["lane_group_connectors"]
        froms, tos = (
            [_id(v) for v in gc.column("from_lane_group_fid")],
            [_id(v) for v in gc.column("to_lane_group_fid")],
        )
        known = blocks | block_connectors
        roadblocks = []
        for i in block_rows:
            fid = L["lane_groups_polygons"].fids[i]
            incoming = tuple(gc.fids[k] for k in range(len(gc.fids)) if tos[k] == fid and gc.fids[k] in known)
            outgoing = tuple(gc.fids[k] for k in range(len(gc.fids)) if froms[k] == fid and gc.fids[k] in known)
            roadblocks.append(
                Roadblock(
                    fid,
                    _ring(L["lane_groups_polygons"].geometry[i]),
                    tuple(lanes_by_block.get(fid, ())),
                    incoming,
                    outgoing,
                    False,
                )
            )
        for i in connector_rows:
            fid = gc.fids[i]
            roadblocks.append(
                Roadblock(
                    fid,
                    _ring(gc.geometry[i]),
                    tuple(lanes_by_block.get(fid, ())),
                    tuple(x for x in (froms[i],) if x in known),
                    tuple(x for x in (tos[i],) if x in known),
                    True,
                )
            )
        areas = {}
        for name in ("intersections", "carpark_areas"):
            layer = L[name]
            areas[name] = tuple(Area(layer.fids[i], _ring(layer.geometry[i])) for i in near(layer))
        return MapData(tuple(lanes), tuple(roadblocks), areas["intersections"], areas["carpark_areas"])

    def _baselines(self) -> dict[tuple[str, str], np.ndarray]:
        cache = self.__dict__.get("_baseline_cache")
        if cache is None:
            layer = self.layers["baseline_paths"]
            cache = {}
            for lane, conn, geometry in zip(
                layer.column("lane_fid"), layer.column("lane_connector_fid"), layer.geometry, strict=False
            ):
                key = ("lane", _id(lane)) if _id(lane) is not None else ("connector", _id(conn))
                if key in cache:
                    raise NuPlanMapError(f"{self.path}: more than one baseline path for {key[0]} {key[1]}")
                cache[key] = without_repeated_points(np.asarray(shapely.get_coordinates(geometry), dtype=np.float64))
            self.__dict__["_baseline_cache"] = cache
        return cache

    def _baseline(self, baselines: dict, kind: str, fid: str) -> np.ndarray:
        try:
            return baselines[(kind, fid)]
        except KeyError:
            raise NuPlanMapError(f"{self.path}: {kind} {fid} has no baseline path") from None


@lru_cache(maxsize=4)
def open_map(path: str) -> NuPlanMap:
    return NuPlanMap(Path(path))


def nuplan_lanes_near(
    location: str, center_xy: np.ndarray, map_root: str | os.PathLike | None = None, radius: float = SCENE_MAP_RADIUS
) -> MapData:
    """The map objects within `radius` of a point, from `$NUPLAN_MAPS_ROOT` (or `map_root`)."""
    path = gpkg_path(map_root_from_env(map_root), location)
    return open_map(str(path)).scene_map(np.asarray(center_xy, dtype=np.float64), [], radius)


def _id(value) -> str | None:
    """A link column value (int, float with NaN for NULL, None) as a fid string."""
    if value is None:
        return None
    try:
        if isinstance(value, float) and np.isnan(value):
            return None
        return str(int(value))
    except (TypeError, ValueError):
        return None


def _speed(value) -> float | None:
    return None if value is None or (isinstance(value, float) and np.isnan(value)) else float(value)


def _ring(geometry) -> np.ndarray:
    if geometry.geom_type == "MultiPolygon":
        geometry = max(geometry.geoms, key=lambda g: g.area)
    return np.asarray(geometry.exterior.coords, dtype=np.float64)


def _reproject(geometry: np.ndarray, source: str, target: str) -> np.ndarray:
    try:
        from pyproj import Transformer
    except ImportError:
        raise NuPlanMapError(
            f"map layers are stored in {source} but the map is in {target}: install pyproj to reproject"
        ) from None
    transform = Transformer.from_crs(source, target, always_xy=True).transform
    return shapely.transform(geometry, lambda xy: np.column_stack(transform(xy[:, 0], xy[:, 1])))
