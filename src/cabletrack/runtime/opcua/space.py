"""The tracker's address space (namespace ``urn:cabletrack:tracker``) and its update from a Snapshot.

Every variable is read-only, under the object ``Tracker`` (node ids ``ns=<i>;s=Tracker.<path>``,
e.g. ``Tracker.Measured.Position``); numeric variables with a unit are ``AnalogUnitType`` with their
``EngineeringUnits`` (:mod:`.units`); every value of one cycle carries the cycle's time as its source
timestamp. A value the cycle does not have (no valid measurement, no drive feedback) is written
with the status ``BadNoData``; before the first cycle every value is ``BadWaitingForInitialData``.
The table of the variables is :data:`VARIABLES` (docs/opcua.md shows it).

The receiver's axis is +z_R (docs/conventions.md); its azimuth is east of north and its elevation
above the horizon, as the sun's (``sun.position.sun_vector_from_angles`` is the inverse).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
from dataclasses import dataclass

import numpy as np
from asyncua import ua

from cabletrack.runtime.status import Snapshot, event_dict

from .units import eu_information

__all__ = ["NAMESPACE", "Var", "VARIABLES", "STAGES", "az_el_deg", "values_from_snapshot", "TrackerSpace"]

NAMESPACE = "urn:cabletrack:tracker"
STAGES = ("frames", "grouping", "pose", "state", "control", "drives", "cycle", "telemetry")  # the telemetry's


@dataclass(frozen=True)
class Var:
    """One variable. path: under Tracker, dot-separated; vtype: its VariantType; unit: a units.UNITS
    symbol or None; shape: None (scalar), ('n',) per cable, or a fixed shape; doc: its meaning."""

    path: str
    vtype: ua.VariantType
    unit: str | None
    shape: tuple | None
    doc: str


_D, _S, _B, _T, _I = (ua.VariantType.Double, ua.VariantType.String, ua.VariantType.Boolean,
                      ua.VariantType.DateTime, ua.VariantType.Int64)

VARIABLES: tuple[Var, ...] = (
    Var("Cycle", _I, None, None, "the telemetry cycle number of these values"),
    Var("Time", _T, None, None, "the cycle's time (the frames' clock, UTC)"),
    Var("State", _S, None, None, "IDLE | TRACKING | HOLD | STOW | ESTOP"),
    Var("StateReason", _S, None, None, "why the state was entered"),
    Var("StateSince", _T, None, None, "when the state was entered (UTC)"),
    Var("Target.Position", _D, "m", (3,), "the target receiver position in W (x east, y north, z up)"),
    Var("Target.Axis", _D, "1", (3,), "the target receiver axis (+z_R) in W, a unit vector"),
    Var("Target.Azimuth", _D, "deg", None, "the target axis' azimuth, east of north"),
    Var("Target.Elevation", _D, "deg", None, "the target axis' elevation above the horizon"),
    Var("Measured.Valid", _B, None, None, "the cycle's pose measurement is valid"),
    Var("Measured.Position", _D, "m", (3,), "the measured receiver position in W"),
    Var("Measured.Axis", _D, "1", (3,), "the measured receiver axis (+z_R) in W, a unit vector"),
    Var("Measured.Azimuth", _D, "deg", None, "the measured axis' azimuth, east of north"),
    Var("Measured.Elevation", _D, "deg", None, "the measured axis' elevation above the horizon"),
    Var("Measured.PositionSigma", _D, "m", None, "the measured position's 1-sigma radius, sqrt(trace) of its 3x3 covariance"),
    Var("Measured.Covariance", _D, None, (6, 6), "the pose covariance, rotation [rad] then position [m]: rad^2, rad m, m^2"),
    Var("Errors.Position", _D, "m", None, "measured position minus target, its norm"),
    Var("Errors.Axis", _D, "rad", None, "angle between the measured and the target axes"),
    Var("Cables.Names", _S, None, ("n",), "the cables, in the order of the arrays below"),
    Var("Cables.Commands", _D, "m", ("n",), "the commanded cable lengths (BadNoData when nothing was sent: IDLE, ESTOP)"),
    Var("Cables.DrumAngles", _D, "rad", ("n",), "the winch drums' angles"),
    Var("Cables.Tensions", _D, "N", ("n",), "the cable tensions from the load cells (EURange: the bounds)"),
    Var("Cables.TensionMin", _D, "N", None, "the lower tension bound"),
    Var("Cables.TensionMax", _D, "N", None, "the upper tension bound"),
    Var("Wind.Speed", _D, "m/s", None, "the wind speed"),
    Var("Wind.Direction", _D, "deg", None, "the direction the wind blows from, east of north"),
    *(Var(f"Latency.{s.capitalize()}", _D, "s", None, {"cycle": "wall time of the whole cycle, frames to drives",
                                                       "telemetry": "wall time of the previous row's write"}
          .get(s, f"wall time of the cycle's {s} stage")) for s in STAGES),
    Var("Events.Latest", _S, None, ("k",), "the latest events, oldest first, one JSON object each "
        "(id, time, kind, from_state, to_state, reason)"),
    Var("Events.LastId", _I, None, None, "the id of the newest event"),
)

# per watchdog (Health.<name>.*) and per camera (Cameras.<name>.*)
HEALTH_VARIABLES = (Var("Ok", _B, None, None, "the watchdog is satisfied"),
                    Var("Action", _S, None, None, "what the state machine does while it is not: HOLD | STOW | ESTOP"),
                    Var("Reason", _S, None, None, "why it is not ok ('' when ok)"))
CAMERA_VARIABLES = (Var("Frames", _I, None, None, "frames received since the start"),
                    Var("LastFrame", _T, None, None, "the latest frame's timestamp (UTC)"),
                    Var("FrameRate", _D, "Hz", None, "frames over the last control period"),
                    Var("Blobs", _I, None, None, "blobs in its latest frame (-1: none detected yet)"),
                    Var("Ok", _B, None, None, "its watchdog is satisfied"),
                    Var("Reason", _S, None, None, "why not ('' when ok)"))

METHODS = (("Track", "track", "track the sun (operator)"), ("Hold", "hold", "hold the receiver where it is (operator)"),
           ("Stow", "stow", "bring the receiver to its stow pose (operator)"),
           ("EStop", "estop", "emergency stop (any authenticated user)"),
           ("ResetEStop", "reset", "leave a latched ESTOP, to IDLE (operator)"))


def az_el_deg(axis) -> tuple[float, float]:
    """Azimuth east of north and elevation of a direction (3,) in W [deg] (the inverse of
    ``sun.position.sun_vector_from_angles``; azimuth in [0, 360))."""
    a = np.asarray(axis, float)
    az = math.degrees(math.atan2(a[0], a[1])) % 360.0
    el = math.degrees(math.atan2(a[2], math.hypot(a[0], a[1])))
    return az, el


def _pose(T):
    if T is None:
        return None, None, None, None
    T = np.asarray(T, float)
    axis = T[:3, 2] / np.linalg.norm(T[:3, 2])
    az, el = az_el_deg(axis)
    return T[:3, 3].tolist(), axis.tolist(), az, el


def _num(x):
    return None if x is None else float(x)


def _arr(a):
    return None if a is None else np.asarray(a, float).tolist()


def values_from_snapshot(s: Snapshot) -> dict:
    """The variables' values of one Snapshot, by path (None: the cycle does not have it)."""
    v = {"Cycle": int(s.cycle), "Time": s.time, "State": str(s.state), "StateReason": str(s.state_reason),
         "StateSince": s.state_since}
    v["Target.Position"], v["Target.Axis"], v["Target.Azimuth"], v["Target.Elevation"] = _pose(s.target_T_W_R)
    valid = bool(s.measured_valid)
    v["Measured.Valid"] = valid
    p = _pose(s.measured_T_W_R if valid else None)
    v["Measured.Position"], v["Measured.Axis"], v["Measured.Azimuth"], v["Measured.Elevation"] = p
    v["Measured.PositionSigma"] = s.position_sigma_m
    v["Measured.Covariance"] = _arr(s.covariance) if valid and s.covariance is not None else None
    v["Errors.Position"], v["Errors.Axis"] = _num(s.position_error_m), _num(s.axis_error_rad)
    v["Cables.Commands"], v["Cables.DrumAngles"] = _arr(s.commands_m), _arr(s.drum_angles_rad)
    v["Cables.Tensions"] = _arr(s.tensions_n)
    lo, hi = s.tension_bounds_n if s.tension_bounds_n is not None else (None, None)
    v["Cables.TensionMin"], v["Cables.TensionMax"] = _num(lo), _num(hi)
    v["Wind.Speed"], v["Wind.Direction"] = _num(s.wind_m_s), _num(s.wind_direction_deg)
    for st in STAGES:
        x = s.latency_s.get(st)
        v[f"Latency.{st.capitalize()}"] = None if x is None else float(x)
    for h in s.health:
        v[f"Health.{h.name}.Ok"], v[f"Health.{h.name}.Action"] = bool(h.ok), h.action.value
        v[f"Health.{h.name}.Reason"] = h.reason
    for c in s.cameras:
        rate = c.frame_rate_hz if np.isfinite(c.frame_rate_hz) else None
        for k, x in (("Frames", int(c.frames)), ("LastFrame", c.last_frame), ("FrameRate", rate),
                     ("Blobs", int(c.n_blobs)), ("Ok", bool(c.ok)), ("Reason", c.reason)):
            v[f"Cameras.{c.name}.{k}"] = x
    return v


def _flat(x, var: Var):
    """A value as its Variant's (the covariance flat, its dimensions on the Variant)."""
    if var.shape is not None and len(var.shape) == 2:
        return np.asarray(x, float).reshape(-1).tolist()
    return x


class TrackerSpace:
    """The address space of one server: built once (:meth:`build`), written per cycle (:meth:`update`)."""

    def __init__(self, server, *, cables, cameras, health_names=(), events_kept: int = 20):
        self.server, self.cables, self.cameras = server, list(cables), list(cameras)
        self.health_names = list(health_names)
        self.events_kept = int(events_kept)
        self.idx = None
        self.tracker = None
        self.nodes: dict[str, tuple[ua.NodeId, Var]] = {}
        self._folders: dict[str, object] = {}
        self._events: list[str] = []
        self._event_gen = None
        self._last_event_id = 0
        self._eu_range = None

    # --- building -----------------------------------------------------------------------------
    async def build(self, method_callback) -> None:
        """Create the objects, variables, methods and the event type. method_callback(command) -> an
        async callable(parent, *args) for each method."""
        s = self.server
        self.idx = await s.register_namespace(NAMESPACE)
        self.tracker = await s.nodes.objects.add_object(ua.NodeId("Tracker", self.idx), ua.QualifiedName("Tracker", self.idx))
        self._folders[""] = self.tracker
        for var in VARIABLES:
            await self._add(var.path, var)
        for name in self.health_names:
            await self._add_group("Health", name, HEALTH_VARIABLES)
        for name in self.cameras:
            await self._add_group("Cameras", name, CAMERA_VARIABLES)
        names_id, _ = self.nodes["Cables.Names"]
        await s.write_attribute_value(names_id, ua.DataValue(ua.Variant(self.cables, ua.VariantType.String)))
        out = [_argument("RequestId", ua.ObjectIds.UInt32, "the request's number in the operator channel"),
               _argument("Status", ua.ObjectIds.String, "what happened to the command")]
        for bname, command, doc in METHODS:
            m = await self.tracker.add_method(ua.NodeId(f"Tracker.{bname}", self.idx), ua.QualifiedName(bname, self.idx),
                                              method_callback(command), [], out)
            await m.write_attribute(ua.AttributeIds.Description, ua.DataValue(ua.Variant(ua.LocalizedText(doc))))
        etype = await s.create_custom_event_type(
            self.idx, "TrackerEventType", ua.ObjectIds.BaseEventType,
            [("Kind", ua.VariantType.String), ("FromState", ua.VariantType.String),
             ("ToState", ua.VariantType.String), ("Reason", ua.VariantType.String), ("Cycle", ua.VariantType.Int64)])
        self._event_gen = await s.get_event_generator(etype, self.tracker)

    async def _folder(self, path: str):
        if path in self._folders:
            return self._folders[path]
        parent_path, _, name = path.rpartition(".")
        parent = await self._folder(parent_path)
        node = await parent.add_object(ua.NodeId(f"Tracker.{path}", self.idx), ua.QualifiedName(name, self.idx))
        self._folders[path] = node
        return node

    async def _add_group(self, folder: str, name: str, variables) -> None:
        for var in variables:
            await self._add(f"{folder}.{name}.{var.path}", var)

    async def _add(self, path: str, var: Var) -> None:
        parent_path, _, name = path.rpartition(".")
        parent = await self._folder(parent_path)
        nodeid = ua.NodeId(f"Tracker.{path}", self.idx)
        attrs = ua.VariableAttributes()
        attrs.DisplayName = ua.LocalizedText(name)
        attrs.Description = ua.LocalizedText(var.doc + (f" [{var.unit}]" if var.unit else ""))
        attrs.DataType = ua.NodeId(_DATATYPE[var.vtype])
        if var.shape is None:
            attrs.ValueRank = ua.ValueRank.Scalar
        else:
            attrs.ValueRank = len(var.shape)
            attrs.ArrayDimensions = [d if isinstance(d, int) else (len(self.cables) if d == "n" else 0) for d in var.shape]
        attrs.Value = ua.Variant(None, ua.VariantType.Null)
        attrs.AccessLevel = attrs.UserAccessLevel = ua.AccessLevel.CurrentRead.mask
        attrs.WriteMask = attrs.UserWriteMask = 0
        attrs.Historizing = False
        item = ua.AddNodesItem(RequestedNewNodeId=nodeid, BrowseName=ua.QualifiedName(name, self.idx),
                               NodeClass=ua.NodeClass.Variable, ParentNodeId=parent.nodeid,
                               ReferenceTypeId=ua.NodeId(ua.ObjectIds.HasComponent),
                               TypeDefinition=ua.NodeId(ua.ObjectIds.AnalogUnitType if var.unit
                                                        else ua.ObjectIds.BaseDataVariableType),
                               NodeAttributes=attrs)
        (res,) = await self.server.iserver.isession.add_nodes([item])
        res.StatusCode.check()
        node = self.server.get_node(nodeid)
        if var.unit:
            await node.add_property(ua.NodeId(f"Tracker.{path}.EngineeringUnits", self.idx),
                                    ua.QualifiedName("EngineeringUnits", 0), eu_information(var.unit),
                                    datatype=ua.NodeId(ua.ObjectIds.EUInformation))
        if path == "Cables.Tensions":
            self._eu_range = await node.add_property(ua.NodeId("Tracker.Cables.Tensions.EURange", self.idx),
                                                     ua.QualifiedName("EURange", 0), ua.Range(0.0, 0.0),
                                                     datatype=ua.NodeId(ua.ObjectIds.Range))
        await self.server.write_attribute_value(nodeid, ua.DataValue(StatusCode=ua.StatusCode(ua.StatusCodes.BadWaitingForInitialData)))
        self.nodes[path] = (nodeid, var)

    # --- updating -----------------------------------------------------------------------------
    async def update(self, snap: Snapshot, events=()) -> None:
        """Write one cycle's values (and events: ``(id, Event)`` pairs, as ``StatusBoard.events_since``
        gives them); fires a TrackerEvent per event. No await between the writes yields to a client
        request (asyncua's address space writes synchronously), so a read sees one cycle's values."""
        values = values_from_snapshot(snap)
        for eid, ev in events:
            self._events.append(json.dumps(event_dict(eid, ev)))
        self._events = self._events[-self.events_kept:]
        if events:
            self._last_event_id = int(events[-1][0])
        values["Events.Latest"] = list(self._events)
        values["Events.LastId"] = self._last_event_id
        for path in values:
            if path not in self.nodes and (path.startswith("Health.") or path.startswith("Cameras.")):
                folder, rest = path.split(".", 1)
                name = rest.rsplit(".", 1)[0]
                await self._add_group(folder, name, HEALTH_VARIABLES if folder == "Health" else CAMERA_VARIABLES)
        src = _utc(snap.time)
        now = _dt.datetime.now(_dt.timezone.utc)
        for path, x in values.items():
            nodeid, var = self.nodes[path]
            if x is None:
                dv = ua.DataValue(StatusCode=ua.StatusCode(ua.StatusCodes.BadNoData), SourceTimestamp=src,
                                  ServerTimestamp=now)
            else:
                variant = ua.Variant(_flat(x, var), var.vtype,
                                     Dimensions=list(var.shape) if var.shape is not None and len(var.shape) == 2 else None)
                dv = ua.DataValue(variant, SourceTimestamp=src, ServerTimestamp=now)
            await self.server.write_attribute_value(nodeid, dv)
        if snap.tension_bounds_n is not None and self._eu_range is not None:
            lo, hi = snap.tension_bounds_n
            await self._eu_range.write_value(ua.Range(float(lo), float(hi)))
        for eid, ev in events:
            e = self._event_gen.event
            e.Kind, e.FromState, e.ToState, e.Reason, e.Cycle = ev.kind, ev.from_state, ev.to_state, ev.reason, int(snap.cycle)
            e.Severity = 900 if ev.to_state == "ESTOP" and ev.kind == "transition" else (500 if ev.kind == "transition" else 300)
            msg = (f"{ev.from_state} -> {ev.to_state}: {ev.reason}" if ev.kind == "transition"
                   else f"{ev.kind}: {ev.reason}")
            await self._event_gen.trigger(time_attr=_utc(ev.time), message=msg)


def _utc(t):
    if t is None:
        return None
    return t.astimezone(_dt.timezone.utc) if t.tzinfo else t.replace(tzinfo=_dt.timezone.utc)


_DATATYPE = {ua.VariantType.Double: ua.ObjectIds.Double, ua.VariantType.String: ua.ObjectIds.String,
             ua.VariantType.Boolean: ua.ObjectIds.Boolean, ua.VariantType.DateTime: ua.ObjectIds.DateTime,
             ua.VariantType.Int64: ua.ObjectIds.Int64}


def _argument(name: str, datatype: int, doc: str) -> ua.Argument:
    a = ua.Argument()
    a.Name, a.DataType, a.ValueRank = name, ua.NodeId(datatype), ua.ValueRank.Scalar
    a.Description = ua.LocalizedText(doc)
    return a
