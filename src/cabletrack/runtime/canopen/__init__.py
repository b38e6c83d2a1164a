"""The winch drives over CANopen (CiA 301 + CiA 402), see docs/canopen.md.

- :mod:`.od`: the drives' object dictionary (built in code) and the PDO mapping;
- :mod:`.cia402`: the CiA 402 state machine (statuswords, controlwords, transitions);
- :mod:`.config`: the ``[canopen]`` section of ``run.toml`` (:class:`CanopenConfig`);
- :mod:`.bus`: the python-can bus with frame counts per service, the TIME object;
- :mod:`.master`: :class:`CiA402Drives` (the runtime's ``Drives``), :class:`DriveResetChannel`;
- :mod:`.twin`: :func:`serve_twin_drives`, the twin's drives as CANopen nodes.

The names below are imported when first used, so that ``runtime.config`` reads the section class
without loading python-can.
"""

from .config import CanopenConfig

__all__ = ["CanopenConfig", "CiA402Drives", "DriveEvent", "DriveResetChannel", "CanopenError",
           "serve_twin_drives", "TwinDriveServer"]


def __getattr__(name):
    if name in ("CiA402Drives", "DriveEvent", "DriveResetChannel", "CanopenError"):
        from . import master

        return getattr(master, name)
    if name in ("serve_twin_drives", "TwinDriveServer"):
        from . import twin

        return getattr(twin, name)
    raise AttributeError(name)
