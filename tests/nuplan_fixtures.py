"""Writers for test fixtures in the real on-disk formats: nuPlan GeoPackage maps (plain sqlite3, as
nuPlan's map API reads) and OpenScene log pickles. Written by the tests, never
committed as binaries."""

from __future__ import annotations

import json
import pickle
import sqlite3
import struct
from pathlib import Path

import numpy as np
import shapely

LOCATIONS = {
    "us-nv-las-vegas-strip": "9.15.1915",
    "sg-one-north": "9.17.1964",
    "us-ma-boston": "9.12.1817",
    "us-pa-pittsburgh-hazelwood": "9.17.1937",
}
SRS = 32611
# origin of the fixture world in UTM 11N (the Strip); map objects are placed relative to it
ORIGIN = np.array([664_000.0, 3_996_000.0])


def _blob(geometry) -> bytes:
    minx, miny, maxx, maxy = geometry.bounds
    return (
        b"GP"
        + bytes([0, 0x03])
        + struct.pack("<i", SRS)
        + struct.pack("<4d", minx, maxx, miny, maxy)
        + shapely.to_wkb(geometry)
    )


def _rect(x0, x1, y0, y1):
    return shapely.Polygon([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])


def fixture_world() -> dict:
    """Two roadblocks A (2 lanes, x 0..100) and B (x 120..220) joined by an intersection
    (x 100..120) with two straight lane connectors; lanes 3.5 m wide, y in [-3.5, 3.5]; a carpark."""
    o = ORIGIN
    world = {"blocks": [], "lanes": [], "connectors": [], "block_connectors": [], "intersections": [], "carparks": []}
    world["blocks"] = [
        (1, _rect(o[0], o[0] + 100, o[1] - 3.5, o[1] + 3.5)),
        (2, _rect(o[0] + 120, o[0] + 220, o[1] - 3.5, o[1] + 3.5)),
    ]
    for block, x0 in ((1, 0.0), (2, 120.0)):
        for index, (y0, y1) in enumerate(((0.0, 3.5), (-3.5, 0.0))):  # lane_index 0 = left
            fid = 10 * block + index + 1
            yc = (y0 + y1) / 2
            line = shapely.LineString([(o[0] + x0 + t, o[1] + yc) for t in np.linspace(0, 100, 11)])
            world["lanes"].append(
                {
                    "fid": fid,
                    "block": block,
                    "index": index,
                    "polygon": _rect(o[0] + x0, o[0] + x0 + 100, o[1] + y0, o[1] + y1),
                    "baseline": line,
                    "speed": 13.4,
                }
            )
    world["block_connectors"] = [(3, _rect(o[0] + 100, o[0] + 120, o[1] - 3.5, o[1] + 3.5), 1, 2)]
    for k, (exit_fid, entry_fid, yc) in enumerate(((11, 21, 1.75), (12, 22, -1.75))):
        line = shapely.LineString([(o[0] + 100 + t, o[1] + yc) for t in np.linspace(0, 20, 5)])
        world["connectors"].append(
            {
                "fid": 31 + k,
                "exit": exit_fid,
                "entry": entry_fid,
                "line": line,
                "polygon": _rect(o[0] + 100, o[0] + 120, o[1] + yc - 1.75, o[1] + yc + 1.75),
                "speed": 13.4,
            }
        )
    world["intersections"] = [(40, _rect(o[0] + 100, o[0] + 120, o[1] - 3.5, o[1] + 3.5))]
    world["carparks"] = [(50, _rect(o[0] + 20, o[0] + 60, o[1] + 3.5, o[1] + 20))]
    return world


def write_gpkg(path: Path, world: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.unlink(missing_ok=True)
    db = sqlite3.connect(path)
    db.execute("PRAGMA application_id = 1196444487")
    db.execute("PRAGMA user_version = 10300")
    db.execute(
        "CREATE TABLE gpkg_spatial_ref_sys (srs_name TEXT, srs_id INTEGER PRIMARY KEY, organization TEXT, "
        "organization_coordsys_id INTEGER, definition TEXT, description TEXT)"
    )
    db.execute(
        "INSERT INTO gpkg_spatial_ref_sys VALUES ('WGS 84 / UTM zone 11N', ?, 'EPSG', ?, 'undefined', '')", (SRS, SRS)
    )
    db.execute(
        "CREATE TABLE gpkg_contents (table_name TEXT PRIMARY KEY, data_type TEXT, identifier TEXT, description "
        "TEXT, last_change TEXT, min_x REAL, min_y REAL, max_x REAL, max_y REAL, srs_id INTEGER)"
    )
    db.execute(
        "CREATE TABLE gpkg_geometry_columns (table_name TEXT, column_name TEXT, geometry_type_name TEXT, srs_id "
        "INTEGER, z TINYINT, m TINYINT)"
    )
    db.execute("CREATE TABLE meta (key TEXT, value TEXT)")
    db.executemany(
        "INSERT INTO meta VALUES (?, ?)",
        [("projectedCoordSystem", f"EPSG:{SRS}"), ("geographicCoordSystem", "EPSG:4326")],
    )

    def table(name: str, kind: str, columns: list[tuple[str, str]], rows: list[tuple]):
        cols = ", ".join(f"{c} {t}" for c, t in columns)
        db.execute(f"CREATE TABLE {name} (fid INTEGER PRIMARY KEY, geom BLOB{', ' + cols if cols else ''})")
        db.execute(
            "INSERT INTO gpkg_contents VALUES (?, 'features', ?, '', '2026-01-01T00:00:00Z', 0, 0, 0, 0, ?)",
            (name, name, SRS),
        )
        db.execute("INSERT INTO gpkg_geometry_columns VALUES (?, 'geom', ?, ?, 0, 0)", (name, kind, SRS))
        marks = ", ".join("?" * (2 + len(columns)))
        db.executemany(f"INSERT INTO {name} VALUES ({marks})", [(r[0], _blob(r[1]), *r[2:]) for r in rows])

    table("lane_groups_polygons", "POLYGON", [], [(f, g) for f, g in world["blocks"]])
    table(
        "lanes_polygons",
        "POLYGON",
        [
            ("lane_fid", "INTEGER"),
            ("lane_group_fid", "INTEGER"),
            ("lane_index", "INTEGER"),
            ("left_boundary_fid", "INTEGER"),
            ("right_boundary_fid", "INTEGER"),
            ("speed_limit_mps", "REAL"),
        ],
        [
            (
                lane["fid"],
                lane["polygon"],
                lane["fid"],
                lane["block"],
                lane["index"],
                900 + lane["fid"],
                950 + lane["fid"],
                lane["speed"],
            )
            for lane in world["lanes"]
        ],
    )
    table(
        "lane_group_connectors",
        "POLYGON",
        [("from_lane_group_fid", "INTEGER"), ("to_lane_group_fid", "INTEGER"), ("intersection_fid", "INTEGER")],
        [(f, g, a, b, world["intersections"][0][0]) for f, g, a, b in world["block_connectors"]],
    )
    table(
        "lane_connectors",
        "LINESTRING",
        [
            ("exit_lane_fid", "INTEGER"),
            ("entry_lane_fid", "INTEGER"),
            ("lane_group_connector_fid", "INTEGER"),
            ("intersection_fid", "INTEGER"),
            ("speed_limit_mps", "REAL"),
            ("traffic_light_stop_line_fids", "TEXT"),
        ],
        [
            (
                c["fid"],
                c["line"],
                c["exit"],
                c["entry"],
                world["block_connectors"][0][0],
                world["intersections"][0][0],
                c["speed"],
                "",
            )
            for c in world["connectors"]
        ],
    )
    table(
        "gen_lane_connectors_scaled_width_polygons",
        "POLYGON",
        [("lane_connector_fid", "INTEGER"), ("left_boundary_fid", "INTEGER"), ("right_boundary_fid", "INTEGER")],
        [(600 + c["fid"], c["polygon"], c["fid"], 0, 0) for c in world["connectors"]],
    )
    baselines = [(700 + lane["fid"], lane["baseline"], lane["fid"], None) for lane in world["lanes"]]
    baselines += [(700 + c["fid"], c["line"], None, c["fid"]) for c in world["connectors"]]
    table("baseline_paths", "LINESTRING", [("lane_fid", "INTEGER"), ("lane_connector_fid", "INTEGER")], baselines)
    table("intersections", "POLYGON", [], world["intersections"])
    table("carpark_areas", "POLYGON", [], world["carparks"])
    for name in ("crosswalks", "walkways", "stop_polygons", "road_segments", "generic_drivable_areas"):
        table(name, "POLYGON", [], [])
    db.commit()
    db.close()


def write_map_root(root: Path, world: dict) -> Path:
    """A devkit-shaped map root: the version JSON and one GPKG per location (the same file)."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "nuplan-maps-v1.0.json").write_text(
        json.dumps({loc: {"version": v, "layers": {}} for loc, v in LOCATIONS.items()})
    )
    for loc, version in LOCATIONS.items():
        write_gpkg(root / loc / version / "map.gpkg", world)
    return root


def _quaternion(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def fixture_frames(log_name: str = "2021.05.12.22.00.38_veh-35_01008_01518", count: int = 16) -> list[dict]:
    """Frames at 2 Hz: the ego drives along lane 11 at 8 m/s; a lead car 20 m ahead at 6 m/s and a
    cone on the right lane; a red light on connector 31 from frame 6 on."""
    frames = []
    for k in range(count):
        t = 0.5 * k
        x, y, yaw = ORIGIN[0] + 5.0 + 8.0 * t, ORIGIN[1] + 1.75, 0.0
        lead_x = 25.0 + 6.0 * t
        boxes = np.array(
            [
                [lead_x - (x - ORIGIN[0]), 0.0, 0.8, 4.6, 1.9, 1.6, 0.0],
                [50.0 - (x - ORIGIN[0]), -3.5, 0.3, 0.5, 0.5, 0.8, 0.0],
            ]
        )
        frames.append(
            {
                "token": f"tok{k:04d}abcdef{k:02d}",
                "timestamp": 1_620_857_000_000_000 + 500_000 * k,
                "log_name": log_name,
                "scene_token": "scene0001",
                "map_location": "las_vegas",
                "ego2global_translation": np.array([x, y, 0.0]),
                "ego2global_rotation": np.array(_quaternion(yaw)),
                "ego_dynamic_state": [8.0, 0.0, 0.0, 0.0],
                "driving_command": np.array([0, 1, 0, 0]),
                "roadblock_ids": ["1", "3", "2"] if k != 3 else [],
                "traffic_lights": [(31, k >= 6)],
                "anns": {
                    "gt_boxes": boxes,
                    "gt_names": np.array(["vehicle", "traffic_cone"]),
                    "gt_velocity_3d": np.array([[6.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
                    "instance_tokens": np.array(["inst_lead", "inst_cone"]),
                    "track_tokens": np.array(["track_lead", "track_cone"]),
                },
                "cams": {
                    "CAM_F0": {
                        "data_path": f"{log_name}/CAM_F0/{k:04d}.jpg",
                        "sensor2lidar_rotation": np.eye(3),
                        "sensor2lidar_translation": np.zeros(3),
                        "cam_intrinsic": np.eye(3),
                        "distortion": np.zeros(5),
                    }
                },
                "lidar_path": f"{log_name}/MergedPointCloud/{k:04d}.pcd",
            }
        )
    return frames


def write_log(path: Path, frames: list[dict]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as handle:
        pickle.dump(frames, handle)
    return path
