"""A synthetic INTERACTION recording: a Lanelet2 map and IDM traffic in the exact INTERACTION CSV layout.

``generate_interaction(out, seed=0)`` writes::

    out/maps/SYN_Merge_Crossing.osm                                   (lanelet2, UtmProjector(Origin(0, 0)))
    out/recorded_trackfiles/SYN_Merge_Crossing/vehicle_tracks_000.csv
    out/recorded_trackfiles/SYN_Merge_Crossing/pedestrian_tracks_000.csv

so that ``sgpred convert interaction out`` reads it like the real dataset. The output depends only on the
arguments: the same seed gives byte-identical files.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sgpred.results import ProgressCallback, StageResult, tracked
from sgpred.synth import interaction_map as geo
from sgpred.synth.interaction_options import StageOptions
from sgpred.synth.interaction_traffic import simulate
from sgpred.workspace import Stage, StageRun, refuse_foreign_folder

STAGE = "synth-interaction"

VEHICLE_HEADER = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width"
PEDESTRIAN_HEADER = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy"


@dataclass(frozen=True)
class SynthResult:
    root: Path
    map_path: Path
    vehicle_file: Path
    pedestrian_file: Path | None  # None without pedestrians (INTERACTION has no file then, not an empty one)
    lanelets: dict[str, int]  # lanelet name -> id in the written map
    vehicles: int  # tracks written
    pedestrians: int
    vehicle_rows: int
    pedestrian_rows: int
    recordings: int = 1


def fmt(values: np.ndarray) -> list[str]:
    """Numbers the way the INTERACTION files write them: at most 3 decimals, no trailing zeros."""
    out = []
    for v in np.round(np.asarray(values, dtype=np.float64), 3):
        s = f"{v:.3f}".rstrip("0").rstrip(".")
        out.append("0" if s in ("-0", "") else s)
    return out


def _write_csv(path: Path, header: str, columns: list[list[str]]) -> None:
    lines = [header, *(",".join(row) for row in zip(*columns, strict=True))]
    path.write_text("\n".join(lines) + "\n")


def generate_interaction(
    out: str | Path,
    *,
    seed: int = 0,
    duration_s: float = 60.0,
    vehicles: int = 24,
    pedestrians: int = 4,
    recordings: int = 1,
    progress: ProgressCallback | None = None,
) -> SynthResult:
    """Write the map and ``recordings`` recordings (``vehicle_tracks_NNN`` + ``pedestrian_tracks_NNN``).

    Recording 0 is drawn from ``seed`` alone and recording k > 0 from ``(seed, k)``, so adding recordings
    never changes the earlier ones. Several recordings give scene-level train/val/test splits.
    ``progress`` hears of each recording written (task "synth interaction").
    """
    if duration_s <= 0 or vehicles < 0 or pedestrians < 0 or recordings < 1:
        raise ValueError("duration_s must be > 0, vehicles and pedestrians >= 0, recordings >= 1")
    out = Path(out)
    synth_map = geo.write_map(out / "maps" / f"{geo.LOCATION}.osm")
    folder = out / "recorded_trackfiles" / geo.LOCATION
    folder.mkdir(parents=True, exist_ok=True)
    results = [
        _write_recording(
            folder, k, np.random.default_rng(seed if k == 0 else [seed, k]), duration_s, vehicles, pedestrians
        )
        for k in tracked(range(recordings), progress, "synth interaction", recordings)
    ]
    first = results[0]
    return SynthResult(
        root=out,
        map_path=synth_map.path,
        vehicle_file=first[0],
        pedestrian_file=first[1],
        lanelets=synth_map.lanelets,
        vehicles=sum(r[2] for r in results),
        pedestrians=sum(r[3] for r in results),
        vehicle_rows=sum(r[4] for r in results),
        pedestrian_rows=sum(r[5] for r in results),
        recordings=recordings,
    )


def _write_recording(
    folder: Path, k: int, rng: np.random.Generator, duration_s: float, vehicles: int, pedestrians: int
) -> tuple[Path, Path | None, int, int, int, int]:
    """One recording's CSV files (the pedestrian one only with pedestrians); returns (files, track
    counts, row counts)."""
    traffic = simulate(rng, duration_s, vehicles, pedestrians)
    veh = traffic.vehicles
    n = len(veh["frame_id"])
    vehicle_file = folder / f"vehicle_tracks_{k:03d}.csv"
    _write_csv(
        vehicle_file,
        VEHICLE_HEADER,
        [
            [str(i) for i in veh["track_id"]],
            [str(f) for f in veh["frame_id"]],
            [str(100 * f) for f in veh["frame_id"]],
            ["car"] * n,
            fmt(veh["x"]),
            fmt(veh["y"]),
            fmt(veh["vx"]),
            fmt(veh["vy"]),
            fmt(veh["psi_rad"]),
            fmt(veh["length"]),
            fmt(veh["width"]),
        ],
    )
    ped = traffic.pedestrians
    m = len(ped["frame_id"])
    if m == 0:  # a header-only file is refused by convert, as a truncated recording would be
        return vehicle_file, None, len(np.unique(veh["track_id"])), 0, n, 0
    pedestrian_file = folder / f"pedestrian_tracks_{k:03d}.csv"
    _write_csv(
        pedestrian_file,
        PEDESTRIAN_HEADER,
        [
            list(ped["track_id"]),
            [str(f) for f in ped["frame_id"]],
            [str(100 * f) for f in ped["frame_id"]],
            ["pedestrian/bicycle"] * m,
            fmt(ped["x"]),
            fmt(ped["y"]),
            fmt(ped["vx"]),
            fmt(ped["vy"]),
        ],
    )
    return (
        vehicle_file,
        pedestrian_file,
        len(np.unique(veh["track_id"])),
        len(set(ped["track_id"])),
        n,
        m,
    )


def synth_stage(
    out_dir: Path, options: StageOptions, *, force: bool = False, progress: ProgressCallback | None = None
) -> StageResult:
    """Write the map and recordings into ``out_dir`` as a stage output (skipped when up to date).

    ``counts`` are the manifest's (track and row totals, lanelets); ``info`` holds the ``map`` path, the
    number of ``recordings``, the ``seed`` and the ``lanelets`` (name -> id).
    """
    refuse_foreign_folder(out_dir)
    stage = Stage(out_dir, STAGE, options.params(), inputs={})

    def write(run: StageRun) -> None:
        res = generate_interaction(
            run.path,
            seed=options.seed,
            duration_s=options.duration,
            vehicles=options.vehicles,
            pedestrians=options.pedestrians,
            recordings=options.recordings,
            progress=progress,
        )
        run.counts.update(
            {
                "vehicles": res.vehicles,
                "pedestrians": res.pedestrians,
                "vehicle_rows": res.vehicle_rows,
                "pedestrian_rows": res.pedestrian_rows,
                "lanelets": len(res.lanelets),
            }
        )
        run.info["lanelets"] = res.lanelets
        where = out_dir / res.map_path.relative_to(run.path)
        run.result_info.update(map=where, recordings=res.recordings, lanelets=res.lanelets)

    info = {
        "map": out_dir / "maps" / f"{geo.LOCATION}.osm",
        "recordings": options.recordings,
        "seed": options.seed,
    }
    result = stage.run(write, force=force, info=info)
    if result.skipped and stage.manifest is not None:  # the lanelets as recorded
        return replace(result, info={**result.info, "lanelets": stage.manifest.info.get("lanelets", {})})
    return result
