"""The files users exchange (DESIGN.md, "Files that users exchange"): one reader and one writer per format.

Bottom of the package order (imports numpy and cabletrack.geometry only), so that calibration, pose,
sim and the CLI all read and write these files the same way. Import from the submodules.
"""
