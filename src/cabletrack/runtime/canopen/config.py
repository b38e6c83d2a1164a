"""The ``[canopen]`` section of ``run.toml``: the bus as python-can names it, the drives on it.

::

    [backend]
    drives = "canopen"

    [canopen]
    interface = "socketcan"        # python-can's name: socketcan, pcan, kvaser, serial, udp_multicast, ...
    channel = "can0"               # the interface's channel: can0, PCAN_USBBUS1, /dev/ttyUSB0, 239.74.163.2
    bitrate = 500000               # [bit/s] (interfaces that set it)
    node_ids = {}                  # cable name -> node id; empty: 1, 2, ... in the plant's cable order
    encoder_counts_per_rev = 1048576   # drum encoder increments per drum revolution [1]
    heartbeat_ms = 100             # producer heartbeat time written to each drive (0x1017) [ms]
    heartbeat_timeout_ms = 300     # a drive whose heartbeat is older than this is lost [ms]
    mode = "pp"                    # pp: profile position | csp: cyclic synchronous position
    speed_margin = 0.25            # a set-point may ask up to (1 + this) x the winch speed; beyond: refused
    sync_timeout_ms = 1000         # longest wait for the drives' TPDOs after a SYNC [ms]
    twin = false                   # the drives are the twin's (cabletrack twin serve): may run faster than real time
    options = {}                   # further python-can keyword arguments of the interface

Kept in this module (not in ``runtime.config``) so that the CANopen backend is one package; the run
configuration has one line for it (``canopen: CanopenConfig``).
"""

from __future__ import annotations

from typing import Literal, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator

__all__ = ["CanopenConfig"]


class CanopenConfig(BaseModel):
    """The CANopen bus and its winch drives (module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    interface: str = Field("socketcan", min_length=1, description="python-can interface name.")
    channel: str = Field("can0", min_length=1, description="The interface's channel.")
    bitrate: int = Field(500_000, gt=0, le=8_000_000, description="Bit rate. [bit/s]")
    node_ids: dict[str, int] = Field(default_factory=dict, description="Cable name -> node id (1..127).")
    encoder_counts_per_rev: int = Field(1 << 20, ge=4, le=1 << 30, description="Encoder increments per drum revolution. [1]")
    heartbeat_ms: int = Field(100, ge=10, le=65535, description="Producer heartbeat time of each drive. [ms]")
    heartbeat_timeout_ms: int = Field(300, ge=10, le=65535, description="Heartbeat consumer time. [ms]")
    mode: Literal["pp", "csp"] = Field("pp", description="pp: profile position; csp: cyclic synchronous position.")
    speed_margin: float = Field(0.25, ge=0, le=10, description="Set-points may ask this much over the winch speed. [1]")
    sync_timeout_ms: int = Field(1000, ge=1, le=60000, description="Longest wait for the TPDOs after a SYNC. [ms]")
    sdo_timeout_ms: int = Field(300, ge=1, le=60000, description="SDO response timeout. [ms]")
    start_timeout_ms: int = Field(5000, ge=1, le=600000, description="Longest wait for a drive to answer at start-up. [ms]")
    twin: bool = Field(False, description="The drives are the twin's: the run may be faster than real time.")
    options: dict[str, Union[str, int, float, bool]] = Field(default_factory=dict,
                                                             description="Further python-can arguments.")

    @field_validator("node_ids")
    @classmethod
    def _ids(cls, v):
        bad = {k: i for k, i in v.items() if not 1 <= i <= 127}
        if bad:
            raise ValueError(f"node ids are 1..127, got {bad}")
        if len(set(v.values())) != len(v):
            raise ValueError(f"node ids must be unique, got {v}")
        return v

    def ids_for(self, cables) -> dict[str, int]:
        """Node id per cable for the plant's cable names (in their order); raises ValueError naming
        ``canopen.node_ids`` when it names other cables or leaves some out."""
        cables = list(cables)
        if not self.node_ids:
            if len(cables) > 127:
                raise ValueError(f"canopen.node_ids: {len(cables)} cables do not fit on one bus (127 nodes)")
            return {c: k + 1 for k, c in enumerate(cables)}
        unknown = sorted(set(self.node_ids) - set(cables))
        missing = [c for c in cables if c not in self.node_ids]
        if unknown or missing:
            raise ValueError(f"canopen.node_ids = {self.node_ids}: "
                             + (f"unknown cable(s) {unknown}; " if unknown else "")
                             + (f"no node id for {missing}; " if missing else "")
                             + f"the plant's cables are {cables}")
        return {c: self.node_ids[c] for c in cables}

    def bus_kwargs(self) -> dict:
        """The keyword arguments of ``can.Bus`` (interface, channel, bitrate and the options)."""
        return {"interface": self.interface, "channel": self.channel, "bitrate": self.bitrate, **self.options}
