"""The OPC UA supervisory server of the running service (asyncua): the tracker's state, pose with its
uncertainty, errors, tensions, health and events as subscribable variables; the operator's commands
as methods, for the users of :mod:`cabletrack.runtime.users` and their roles; anonymous sessions
refused by default; Basic256Sha256 Sign & Encrypt with certificates as an option.

- :mod:`.config`: the ``[opcua]`` section of ``run.toml`` (imported by ``runtime.config``: light);
- :mod:`.units`: engineering units (UNECE codes) as OPC UA EUInformation;
- :mod:`.space`: the address space and its update from a status-board Snapshot;
- :mod:`.security`: users, permissions and certificates;
- :mod:`.server`: :class:`~.server.OpcuaServer`, the server in its own thread and event loop;
- :mod:`.client`: a commissioning client (``cabletrack opcua browse|read|call``).

asyncua is imported by :mod:`.server`, :mod:`.space`, :mod:`.security` and :mod:`.client` only.
"""

from .config import OpcuaConfig

__all__ = ["OpcuaConfig"]
