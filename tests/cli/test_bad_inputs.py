"""Bad inputs over the commands, as a new user gives them: for each case no traceback, a non-zero exit
(or, where the input is usable, a warning), a message that names the value and what was expected, and
every good file given to the command byte-identical afterwards.

``CASES`` is the table; ``tally()`` counts, per command, the cases, clear errors, tracebacks, silent
wrong results and good files lost (``python tests/cli/test_bad_inputs.py`` prints it).
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cabletrack.cli.main import app

TIME = "2026-06-21T12:00:00+02:00"
DAY = "2026-06-21"


@dataclass(frozen=True)
class Case:
    command: str          # the command group, for the tally
    args: tuple           # the command line; "{d}" is the fixture folder
    needles: tuple        # what the message must name (the value, what was expected), case-insensitive
    warning: bool = False  # a usable input: exit 0 with a warning instead of an error
    json_error: bool = False  # under --json: the {"error": {...}} object on stdout


CASES = [
    # sun: durations need a unit, IANA zones, times with an offset, dates, plant files
    Case("sun", ("sun", "--lat", "40", "--lon", "-3", "--date", DAY, "--step", "10"), ("'10'", "unit", "min")),
    Case("sun", ("sun", "--lat", "40", "--lon", "-3", "--date", DAY, "--tz", "Madrid"),
         ("unknown time zone 'Madrid'", "Europe/Madrid")),
    Case("sun", ("sun", "--lat", "40", "--lon", "-3", "--time", TIME, "--tz", "+02:00"), ("'+02:00'", "IANA")),
    Case("sun", ("sun", "--plant", "mosaic-30m", "--time", "2026-06-21T12:00:00"), ("2026-06-21T12:00:00", "offset")),
    Case("sun", ("sun", "--plant", "mosaic-30m", "--time", "noon"), ("'noon'", "ISO-8601")),
    Case("sun", ("sun", "--plant", "mosaic-30m", "--time", DAY), (DAY, "--date")),
    Case("sun", ("sun", "--plant", "mosaic-30m", "--date", "2026-13-01"), ("2026-13-01", "YYYY-MM-DD")),
    Case("sun", ("sun", "--plant", "mosaic-30m", "--date", DAY, "--step", "2m"), ("'2m'", "min")),
    Case("sun", ("sun", "--plant", "mosaic-30m", "--date", DAY, "--step", "0s"), ("'0s'", "positive")),
    Case("sun", ("sun", "--plant", "{d}/latin1.toml", "--time", TIME), ("latin1.toml", "UTF-8")),
    Case("sun", ("sun", "--plant", "{d}/inf.toml", "--time", TIME), ("receiver.mass_kg", "inf", "finite")),
    Case("sun", ("sun", "--lat", "40", "--lon", "-3", "--time", TIME, "--temperature", "77"), ("77", "Fahrenheit")),
    Case("sun", ("sun", "--lat", "40", "--lon", "-3", "--time", TIME, "--pressure", "1013"), ("1013", "hPa")),
    Case("sun", ("sun", "--lat", "95", "--lon", "-3", "--time", TIME), ("95", "[-90, 90]")),
    Case("sun", ("sun", "--lat", "40", "--lon", "-3", "--alt", "nan", "--time", TIME), ("nan", "metres")),
    Case("sun", ("sun", "--lat", "40", "--lon", "-3", "--date", DAY, "--tz", "Madrid", "--json"),
         ("Madrid", "Europe/Madrid"), json_error=True),
    Case("sun", ("sun", "--plant", "mosaic-30m", "--date", DAY, "--step", "10", "--json"), ("10", "unit"),
         json_error=True),
    # aim
    Case("aim", ("aim", "--plant", "mosaic-30m", "--date", DAY, "--step", "10"), ("'10'", "unit")),
    Case("aim", ("aim", "--plant", "mosaic-30m", "--date", DAY, "--step", "-5min"), ("'-5min'", "duration")),
    Case("aim", ("aim", "--plant", "mosaic-30m", "--date", DAY, "--step", "30D"), ("'30D'", "at most 1D")),
    Case("aim", ("aim", "--plant", "mosaic-30m", "--date", DAY, "--plot", "{d}/afile/sun.png"),
         ("afile", "regular file")),
    Case("aim", ("aim", "--plant", "mosaic-30m", "--date", DAY, "--plot", "{d}/sun.jpg"), ("sun.jpg", ".png")),
    Case("aim", ("aim", "--plant", "{d}/nan.toml", "--time", TIME), ("stow_position_m", "nan", "finite")),
    Case("aim", ("aim", "--plant", "mosaic-30m", "--time", "now", "--tz", "x"), ("--tz",)),  # no such option
    # render
    Case("render", ("render", "--plant", "mosaic-30m", "--camera", "e-low", "--time", TIME, "-o", "{d}/afile/v.png"),
         ("afile", "regular file")),
    Case("render", ("render", "--plant", "mosaic-30m", "--camera", "e-low", "--time", TIME, "-o", "{d}"),
         ("folder", "file name")),
    Case("render", ("render", "--plant", "mosaic-30m", "--camera", "e-low", "--time", TIME, "-o", "{d}/v.tif"),
         ("v.tif", ".png")),
    Case("render", ("render", "--plant", "mosaic-30m", "--camera", "e-low", "--time", TIME, "--pose-deg", "1,2"),
         ("'1,2'", "3 or 6", "[deg]")),
    Case("render", ("render", "--plant", "mosaic-30m", "--camera", "e-low", "--time", TIME, "--pose-deg", "1,2,nan"),
         ("1,2,nan", "finite")),
    Case("render", ("render", "--plant", "mosaic-30m", "--camera", "e-low", "--time", "2026-03-21T13:00"),
         ("2026-03-21T13:00", "offset")),
    Case("render", ("render", "--plant", "mosaic-30m", "--camera", "nope", "--time", TIME), ("'nope'", "e-low")),
    Case("render", ("render", "--plant", "mosaic-30m", "--all", "--time", TIME, "--frames", "{d}/afile"),
         ("afile", "regular file")),
    Case("render", ("render", "coverage", "--plant", "mosaic-30m", "--date", DAY, "--step", "15"),
         ("'15'", "unit")),
    Case("render", ("render", "coverage", "--plant", "mosaic-30m", "--date", "21/06/2026"),
         ("21/06/2026", "YYYY-MM-DD")),
    Case("render", ("render", "scan", "--plant", "mosaic-30m", "--date", DAY, "--step", "90"), ("'90'", "unit")),
    Case("render", ("render", "accuracy", "--plant", "mosaic-30m", "--camera", "e-low", "--time", TIME,
                    "-o", "{d}/afile/a.png"), ("afile", "regular file")),
    # detect
    Case("detect", ("detect", "{d}/frame16.png", "--json"), ("multiples of 256", "8-bit"), warning=True),
    Case("detect", ("detect", "{d}/frame8in16.png"), ("fit in 8 bits",), warning=True),
    Case("detect", ("detect", "{d}/frame.png", "--obs", "{d}/afile/o.json"), ("afile", "regular file")),
    Case("detect", ("detect", "{d}/frame.png", "--obs", "{d}/o.txt"), ("o.txt", ".json")),
    Case("detect", ("detect", "{d}/frame.png", "--draw", "{d}/afile/d.png"), ("afile", "regular file")),
    Case("detect", ("detect", "{d}/frame.png", "--bit-depth", "9"), ("9", "8, 10, 12, 14 or 16")),
    Case("detect", ("detect", "{d}/frame.png", "--obs", "{d}/o.json", "--time", "12:00"), ("'12:00'", "offset")),
    Case("detect", ("detect", "{d}/good.toml"), ("good.toml", "image")),
    Case("detect", ("detect", "{d}/missing.png"), ("missing.png",)),
    # pose
    Case("pose", ("pose", "solve", "--cameras", "{d}/intrinsics.yaml", "--targets", "{d}/leds.csv",
                  "--observations", "{d}/obs.json"), ("intrinsics.yaml", "no extrinsics", "rvec")),
    Case("pose", ("pose", "solve", "--cameras", "{d}/network.yaml", "--targets", "{d}/leds.csv",
                  "--observations", "{d}/obs.json"), ("network.yaml", "network-frame", "world-frame camera network")),
    Case("pose", ("pose", "solve", "--cameras", "{d}/empty.yaml", "--targets", "{d}/leds.csv",
                  "--observations", "{d}/obs.json"), ("empty.yaml", "empty")),
    Case("pose", ("pose", "solve", "--cameras", "{d}/truncated.yaml", "--targets", "{d}/leds.csv",
                  "--observations", "{d}/obs.json"), ("truncated.yaml", "YAML")),
    Case("pose", ("pose", "solve", "--cameras", "{d}/intrinsics.yaml", "--targets", "{d}/leds.csv",
                  "--observations", "{d}/obs.json", "--json"), ("no extrinsics",), json_error=True),
    Case("pose", ("pose", "solve", "--plant", "mosaic-30m", "--observations", "{d}/obs_negative_sigma.json"),
         ("sigma_px", "-1", "positive")),
    Case("pose", ("pose", "solve", "--plant", "mosaic-30m", "--observations", "{d}/obs.json", "--sigma-px", "-1"),
         ("-1", "positive")),
    Case("pose", ("pose", "simulate", "--plant", "mosaic-30m", "--time", TIME, "-o", "{d}/afile/o.json"),
         ("afile", "regular file")),
    Case("pose", ("pose", "simulate", "--plant", "mosaic-30m", "--date", DAY, "--step", "1", "-o", "{d}/o.json"),
         ("'1'", "unit")),
    Case("pose", ("pose", "accuracy", "--plant", "mosaic-30m", "--step", "2"), ("'2'", "unit")),
    Case("pose", ("pose", "accuracy", "--plant", "mosaic-30m", "--plot", "{d}/afile/a.png"),
         ("afile", "regular file")),
    # calib extrinsic
    # calib intrinsic: images checked before any work, outputs never into the images' folder
    Case("calib intrinsic", ("calib", "intrinsic", "{d}/frame.png", "{d}/frame.png", "--pattern", "chessboard", "--cols", "9", "--rows", "6", "--spacing-m", "0.03", "-o",
                             "{d}/../ci.yaml"), ("more than once", "frame.png")),
    Case("calib intrinsic", ("calib", "intrinsic", "{d}/frame.png", "{d}/frame8in16.png", "{d}/nope.png", "--pattern", "chessboard", "--cols", "9", "--rows", "6", "--spacing-m", "0.03",
                             "-o", "{d}/../ci.yaml"), ("do not exist", "nope.png")),
    Case("calib intrinsic", ("calib", "intrinsic", "{d}/frame.png", "{d}/frame8in16.png", "--pattern", "chessboard", "--cols", "9", "--rows", "6", "--spacing-m", "0.03", "-o",
                             "{d}/cam.yaml"), ("cam.yaml", "inside the input folder")),
    Case("calib intrinsic", ("calib", "intrinsic", "{d}/frame.png", "--pattern", "chessboard", "--cols", "9", "--rows", "6", "--spacing-m", "0.03", "-o", "{d}/../ci.txt"),
         ("ci.txt", ".yaml")),
    Case("calib extrinsic", ("calib", "extrinsic", "--observations", "{d}/ring.jsonl", "--intrinsics",
                             "{d}/ring_intrinsics.yaml", "--reference", "{d}/targets_mm.csv", "-o", "{d}/new.yaml"),
         ("targets_mm.csv", "millimetres", "metres")),
    Case("calib extrinsic", ("calib", "extrinsic", "--observations", "{d}/ring.jsonl", "--intrinsics",
                             "{d}/ring_intrinsics.yaml", "--layout", "{d}/leds_mm.csv", "-o", "{d}/new.yaml"),
         ("leds_mm.csv", "millimetres")),
    Case("calib extrinsic", ("calib", "extrinsic", "--observations", "{d}/ring.jsonl", "--intrinsics",
                             "{d}/ring_intrinsics.yaml", "-o", "{d}/world.yaml"),
         ("world.yaml", "world-frame", "--force")),
    Case("calib extrinsic", ("calib", "extrinsic", "--observations", "{d}/ring_nan.jsonl", "--intrinsics",
                             "{d}/ring_intrinsics.yaml", "-o", "{d}/new_nan.yaml", "--json"),
         ("1 blob(s) dropped", "NaN"), warning=True),
    Case("calib extrinsic", ("calib", "extrinsic", "--observations", "{d}/ring.jsonl", "-o", "{d}/afile/n.yaml"),
         ("afile", "regular file")),
    Case("calib extrinsic", ("calib", "extrinsic", "--observations", "{d}/ring.jsonl", "-o", "{d}/n.json"),
         ("n.json", ".yaml")),
    Case("calib extrinsic", ("calib", "extrinsic", "--observations", "{d}/ring.jsonl", "-o", "{d}/n.yaml",
                             "--plot", "{d}/n.svg"), ("n.svg", ".png")),
    Case("calib extrinsic", ("calib", "extrinsic", "--observations", "{d}/mcsc", "-o", "{d}/mcsc/net.yaml"),
         ("mcsc", "input folder")),
    Case("calib extrinsic", ("calib", "extrinsic", "--observations", "{d}/ring.jsonl", "--intrinsics",
                             "{d}/truncated.yaml", "-o", "{d}/n.yaml"), ("truncated.yaml", "YAML")),
    Case("calib extrinsic", ("calib", "extrinsic", "--observations", "{d}/ring.jsonl", "--format", "csv",
                             "-o", "{d}/n.yaml"), ("'csv'", "mcsc")),
    # plant
    Case("plant", ("plant", "validate", "{d}/latin1.toml"), ("latin1.toml", "UTF-8")),
    Case("plant", ("plant", "validate", "{d}/inf.toml"), ("receiver.mass_kg", "finite")),
    Case("plant", ("plant", "validate", "{d}/nan.toml", "--json"), ("stow_position_m", "finite")),
    Case("plant", ("plant", "show", "{d}/inf.toml"), ("receiver.mass_kg", "finite")),
    Case("plant", ("plant", "export", "mosaic-30m", "-o", "{d}/afile/p.toml"), ("afile", "regular file")),
    Case("plant", ("plant", "export", "mosaic-30m", "-o", "{d}/good.toml"), ("good.toml", "--force")),
    Case("plant", ("plant", "export", "nope"), ("'nope'", "mosaic-30m")),
    # demo (refused before any work)
    Case("demo", ("demo", "--step", "15"), ("'15'", "unit")),
    Case("demo", ("demo", "--out", "{d}/afile"), ("afile", "regular file")),
    Case("demo", ("demo", "--kinematics", "rigid"), ("'rigid'", "catenary")),
    # cdpr
    Case("cdpr", ("cdpr", "ik", "--plant", "mosaic-30m", "--pose-deg", "0,0,20,0,0"), ("'0,0,20,0,0'", "3 or 6 finite numbers",
                                                                                     "[deg]")),
    Case("cdpr", ("cdpr", "ik", "--plant", "mosaic-30m", "--pose", "0,3,9,0,0,0"), ("--pose", "renamed --pose-deg", "degrees")),
    Case("cdpr", ("cdpr", "fk", "--plant", "mosaic-30m", "--lengths", "20,20,20,20,20,20,20,20", "--prior", "0,3,9,0,0,0"),
         ("--prior", "--prior-deg")),
    Case("render", ("render", "--plant", "mosaic-30m", "--camera", "e-low", "--time", TIME, "--pose", "0,3,9"),
         ("--pose", "--pose-deg")),
    Case("cdpr", ("cdpr", "ik", "--plant", "mosaic-30m", "--pose-deg", "0,0,nan,0,0,0"), ("nan", "finite")),
    Case("cdpr", ("cdpr", "ik", "--plant", "mosaic-30m", "--time", TIME, "--wind", "5,0"), ("'5,0'", "3 finite")),
    Case("cdpr", ("cdpr", "ik", "--plant", "mosaic-30m", "--time", "2026-06-21 12:00"), ("2026-06-21 12:00", "offset")),
    Case("cdpr", ("cdpr", "fk", "--plant", "mosaic-30m", "--lengths", "1,2"), ("'1,2'", "finite numbers")),
    Case("cdpr", ("cdpr", "fk", "--plant", "mosaic-30m", "--lengths", "1,1,1,1,1,1,1,1"), ("ne-upper 1 m", "[5, 35] m")),
    Case("cdpr", ("cdpr", "fk", "--plant", "mosaic-30m", "--lengths", "100,100,100,100,100,100,100,100"),
         ("100 m", "[5, 35] m")),
    Case("cdpr", ("cdpr", "fk", "--plant", "mosaic-30m", "--lengths",
                  "23.377,19.808,23.377,19.808,23.377,19.808,23.377,19.808"), ("safe working load", "30000 N")),
    Case("cdpr", ("cdpr", "workspace", "--plant", "mosaic-30m", "--step", "10"), ("'10'", "unit")),
    Case("cdpr", ("cdpr", "workspace", "--plant", "mosaic-30m", "--step", "60D"), ("'60D'", "at most 31D")),
    Case("cdpr", ("cdpr", "workspace", "--plant", "mosaic-30m", "--plot", "{d}/afile/w.png"),
         ("afile", "regular file")),
    Case("cdpr", ("cdpr", "ik", "--plant", "{d}/inf.toml", "--time", TIME), ("receiver.mass_kg", "finite")),
    # simulate (refused before any work)
    Case("simulate", ("simulate", "--plant", "mosaic-30m", "--date", DAY, "--step", "10", "--out", "{d}/run"),
         ("'10'", "unit")),
    Case("simulate", ("simulate", "--plant", "mosaic-30m", "--date", DAY, "--wind", "500", "--out", "{d}/run"),
         ("500", "0 to 80 m/s")),
    Case("simulate", ("simulate", "--plant", "mosaic-30m", "--date", DAY, "--out", "{d}/afile"),
         ("afile", "regular file")),
    Case("simulate", ("simulate", "--plant", "mosaic-30m", "--date", DAY, "--out", "{d}/afile/run"),
         ("afile", "regular file")),
    Case("simulate", ("simulate", "--plant", "mosaic-30m", "--date", "2026-02-30", "--out", "{d}/run"),
         ("2026-02-30", "YYYY-MM-DD")),
    Case("simulate", ("simulate", "--plant", "{d}/latin1.toml", "--date", DAY, "--out", "{d}/run"), ("UTF-8",)),
    Case("simulate", ("simulate", "--plant", "mosaic-30m", "--date", DAY, "--identify-online", "30s", "--out", "{d}/run"),
         ("--identify-online", "30s")),
    Case("simulate", ("simulate", "--plant", "mosaic-30m", "--date", DAY, "--identify-online", "1", "--out", "{d}/run"),
         ("'1'", "unit")),
    # telemetry
    Case("telemetry", ("telemetry", "summary", "{d}/missing.db"), ("missing.db",)),
    Case("telemetry", ("telemetry", "summary", "{d}/good.toml"), ("good.toml",)),
    Case("telemetry", ("telemetry", "export", "{d}/good.toml", "--format", "xls"), ("'xls'", "csv", "parquet")),
    Case("telemetry", ("telemetry", "export", "{d}/good.toml", "--format", "csv", "-o", "{d}/export"),
         ("good.toml", "not a cabletrack telemetry database")),
    # run: its configuration, its options, its telemetry file (a file of another kind is left as it was)
    Case("run", ("run", "--config", "{d}/missing.toml", "--no-web"), ("missing.toml",)),
    Case("run", ("run", "--config", "{d}/run_speed.toml", "--no-web"), ("speed", "'fast'", "max")),
    Case("run", ("run", "--plant", "mosaic-30m", "--backend", "camera", "--no-web"), ("'camera'", "twin", "replay")),
    Case("run", ("run", "--plant", "mosaic-30m", "--backend", "twin", "--speed", "-3", "--no-web"), ("'-3'", "> 0")),
    Case("run", ("run", "--plant", "mosaic-30m", "--backend", "twin", "--start", "2026-06-21T12:00", "--no-web"),
         ("2026-06-21T12:00", "offset")),
    Case("run", ("run", "--plant", "mosaic-30m", "--backend", "twin", "--telemetry", "{d}/good.toml", "--no-web"),
         ("good.toml", "not a cabletrack telemetry database")),
    Case("run", ("run", "--plant", "mosaic-30m", "--backend", "twin", "--telemetry", "{d}/good.toml", "--no-web",
                 "--json"), ("good.toml", "telemetry"), json_error=True),
    # users, opcua, view, twin, lab
    Case("users", ("users", "add", "{d}/users.toml", "bob", "--role", "viewer", "--password-stdin"), ("8 characters",)),
    Case("users", ("users", "remove", "{d}/nousers.toml", "bob"), ("nousers.toml", "does not exist", "users add")),
    Case("users", ("users", "list", "{d}/good.toml"), ("good.toml", "[[user]]")),
    Case("opcua", ("opcua", "browse", "opc.tcp://localhost:99999/"), ("99999", "opc.tcp://HOST:PORT")),
    Case("opcua", ("opcua", "call", "opc.tcp://127.0.0.1:1/", "Dance", "--user", "x"), ("'Dance'", "Track", "Stow")),
    Case("opcua", ("opcua", "read", "opc.tcp://127.0.0.1:1/", "State"), ("cannot reach", "127.0.0.1")),
    Case("view", ("view", "{d}/missing"), ("missing", "telemetry database", "simulate output folder")),
    Case("view", ("view", "{d}/good.toml"), ("good.toml", "not a cabletrack telemetry database")),
    Case("twin", ("twin", "serve", "--plant", "mosaic-30m", "--cameras", "nope"), ("'nope'", "e-low")),
    Case("twin", ("twin", "serve", "--plant", "mosaic-30m", "--speed", "0"), ("--speed", "> 0")),
    Case("lab", ("lab", "run", "--plant", "mosaic-30m"), ("mosaic-30m", "surveyed")),
    Case("lab", ("lab", "run", "--plant", "lab-1to15", "--recording", "{d}/missing"), ("missing",)),
]


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def make_inputs(d: Path) -> None:
    """The good and bad files the cases use, in folder ``d`` (small: a few kB, made in about a second)."""
    import cv2

    from cabletrack.calibration.synthetic import ring_rig
    from cabletrack.camera import CameraModel, cameras_from_plant, write_camera_file
    from cabletrack.exchange.observations import write_observations
    from cabletrack.plant import load_plant, preset_text

    p = load_plant("mosaic-30m")
    text = preset_text("mosaic-30m")
    (d / "good.toml").write_text(text, encoding="utf-8")
    (d / "latin1.toml").write_bytes(("# caf\u00e9\n" + text).encode("latin-1", "replace"))
    (d / "inf.toml").write_text(re.sub(r"mass_kg\s*=\s*[0-9.eE+-]+", "mass_kg = inf", text, count=1))
    (d / "nan.toml").write_text(re.sub(r"stow_position_m\s*=\s*\[\s*[0-9.eE+-]+", "stow_position_m = [nan", text,
                                       count=1))
    (d / "afile").write_text("a regular file where a folder is expected\n")
    (d / "run_speed.toml").write_text('plant = "mosaic-30m"\nspeed = "fast"\n')
    (d / "mcsc").mkdir()
    cams = cameras_from_plant(p)
    write_camera_file(d / "world.yaml", cams, extra={"frame": "world"})
    write_camera_file(d / "network.yaml", cams, extra={"frame": "network"})
    write_camera_file(d / "intrinsics.yaml", [CameraModel(c.name, c.model, c.width, c.height, c.K, c.dist) for c in cams])
    (d / "empty.yaml").write_bytes(b"")
    good_yaml = (d / "world.yaml").read_text()
    (d / "truncated.yaml").write_text(good_yaml[: len(good_yaml) // 3])
    (d / "leds.csv").write_text("id,x_m,y_m,z_m\n" + "".join(
        f"{i},{x:.6f},{y:.6f},{z:.6f}\n" for i, (x, y, z) in zip(p.led_ids, p.led_positions_m)))
    (d / "leds_mm.csv").write_text("id,x_m,y_m,z_m\n" + "".join(
        f"{i},{1e3 * x:.3f},{1e3 * y:.3f},{1e3 * z:.3f}\n" for i, (x, y, z) in zip(p.led_ids, p.led_positions_m)))
    (d / "targets_mm.csv").write_text("id,x_m,y_m,z_m\n" + "".join(
        f"T{k},{1e3 * c.position_m[0]:.1f},{1e3 * c.position_m[1]:.1f},{1e3 * c.position_m[2]:.1f}\n"
        for k, c in enumerate(p.cameras)))
    r = CliRunner().invoke(app, ["pose", "simulate", "--plant", "mosaic-30m", "--time", TIME, "-o", str(d / "obs.json")])
    assert r.exit_code == 0, r.output
    doc = json.loads((d / "obs.json").read_text())
    cam0 = next(iter(doc["cameras"]))
    doc["cameras"][cam0][0][2] = -1.0
    (d / "obs_negative_sigma.json").write_text(json.dumps(doc))
    rig = ring_rig(n_cameras=3, n_points=60, seed=1)
    write_observations(d / "ring.jsonl", rig.obs.to_frames())
    lines = (d / "ring.jsonl").read_text().splitlines()
    first = json.loads(lines[0])
    first["cameras"][next(iter(first["cameras"]))][0][0] = "NaN"
    (d / "ring_nan.jsonl").write_text("\n".join([json.dumps(first).replace('"NaN"', "NaN")] + lines[1:]) + "\n")
    write_camera_file(d / "ring_intrinsics.yaml", [CameraModel(n, "pinhole", it.width or 752, it.height or 480, it.K,
                                                               it.dist) for n, it in rig.intrinsics.items()])
    # frames: 8-bit spots, as 8-bit, as 16-bit shifted left by 8, as 16-bit with the same values
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:240, 0:320]
    img = 6.0 + rng.normal(0, 1.2, yy.shape)
    for u, v in rng.uniform(30, 200, (8, 2)):
        img += 200 * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / 2.0)
    f8 = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    cv2.imwrite(str(d / "frame.png"), f8)
    cv2.imwrite(str(d / "frame16.png"), f8.astype(np.uint16) * 256)
    cv2.imwrite(str(d / "frame8in16.png"), f8.astype(np.uint16))


GOOD = ("good.toml", "world.yaml", "network.yaml", "intrinsics.yaml", "leds.csv", "obs.json", "ring.jsonl", "ring_intrinsics.yaml",
        "frame.png", "frame16.png", "frame8in16.png", "afile", "run_speed.toml")


@dataclass
class Outcome:
    clear: bool
    traceback: bool
    silent: bool
    lost: list
    output: str


def run_case(case: Case, d: Path) -> Outcome:
    before = {n: _sha(d / n) for n in GOOD}
    args = [a.replace("{d}", str(d)) for a in case.args]
    r = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    out = r.output  # stdout and stderr
    traceback = "Traceback" in out or (r.exception is not None and not isinstance(r.exception, SystemExit))
    low = " ".join(out.split()).lower()
    named = all(n.lower() in low for n in case.needles)
    if case.json_error:
        try:
            err = json.loads(r.stdout)["error"]
            named = named and set(err) >= {"key", "value", "expected", "message"} and err["expected"]
        except (ValueError, KeyError, TypeError):
            named = False
    flagged = (r.exit_code == 0 and "warning" in low) if case.warning else r.exit_code != 0
    lost = [n for n, h in before.items() if _sha(d / n) != h]
    return Outcome(clear=flagged and named and not traceback, traceback=traceback,
                   silent=r.exit_code == 0 and not flagged, lost=lost, output=out)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad_inputs")
    make_inputs(d)
    return d


@pytest.mark.parametrize("case", CASES, ids=[" ".join(c.args)[:70] for c in CASES])
def test_bad_input(case, inputs):
    o = run_case(case, inputs)
    assert not o.traceback, o.output
    assert not o.silent, f"exit 0 without a warning:\n{o.output}"
    assert not o.lost, f"good files changed: {o.lost}"
    assert o.clear, f"the message should name {case.needles}:\n{o.output}"


def test_the_warning_of_8_bit_data_in_a_16_bit_png_is_in_the_json(inputs):
    r = CliRunner().invoke(app, ["detect", str(inputs / "frame16.png"), "--json"])
    ref = CliRunner().invoke(app, ["detect", str(inputs / "frame.png"), "--json"])
    d16, d8 = json.loads(r.stdout)[0], json.loads(ref.stdout)[0]
    assert d16["bit_depth"] == 8 and d16["warnings"] and d8["warnings"] == []
    assert len(d16["blobs"]) == len(d8["blobs"]) == 8


def test_json_error_object(inputs):
    r = CliRunner().invoke(app, ["sun", "--lat", "40", "--lon", "-3", "--date", DAY, "--tz", "Madrid", "--json"])
    assert r.exit_code == 2
    assert json.loads(r.stdout) == {"error": {
        "key": "--tz", "value": "Madrid", "expected": "an IANA name such as Europe/Madrid",
        "message": "unknown time zone 'Madrid'; expected an IANA name such as Europe/Madrid"}}


def tally(d: Path) -> list[tuple]:
    """Per command: cases, clear errors, tracebacks, silent wrong results, good files lost."""
    rows = {}
    for c in CASES:
        o = run_case(c, d)
        r = rows.setdefault(c.command, [0, 0, 0, 0, 0])
        r[0] += 1
        r[1] += o.clear
        r[2] += o.traceback
        r[3] += o.silent
        r[4] += len(o.lost)
    return [(k, *v) for k, v in rows.items()]


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as t:
        make_inputs(Path(t))
        rows = tally(Path(t))
    print(f"{'command':18s} cases  clear  tracebacks  silent  lost")
    for k, *v in rows + [("total", *np.sum([r[1:] for r in rows], axis=0))]:
        print(f"{k:18s} {v[0]:5d} {v[1]:6d} {v[2]:11d} {v[3]:7d} {v[4]:5d}")
