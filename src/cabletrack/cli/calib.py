"""`cabletrack calib ...`: camera calibration. Intrinsic and stability commands live in
calib_intrinsic.py, the network's self-calibration in calib_extrinsic.py."""

import importlib

import typer

app = typer.Typer(no_args_is_help=True, help="Camera calibration: intrinsic, stability, extrinsic (bundle adjustment).")

for _module in ("cabletrack.cli.calib_intrinsic", "cabletrack.cli.calib_extrinsic"):
    try:
        importlib.import_module(_module).register(app)
    except ModuleNotFoundError as _err:
        if _err.name != _module:
            raise
