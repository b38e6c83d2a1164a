"""The live tracker: the cycle, states, watchdogs, telemetry and the backend interfaces.

The runtime talks to cameras, drives, weather and the clock only through the interfaces of
:mod:`cabletrack.runtime.backends`; it never knows which backend (twin, replay, hardware) is behind
them. Import from the submodules: ``states`` (the state machine), ``watchdogs`` (health flags),
``grouping`` (frame sets across cameras), ``telemetry`` (the SQLite record), ``config`` (run.toml),
``backends`` (interfaces, the replay frame source, clocks).
"""
