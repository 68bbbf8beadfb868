"""The records that flow through the application, and the interface of what watches them.

``Frame`` (drivers) -> ``Detection`` (one per sensor and frame) -> ``Command`` (the
policy's output) -> ``Decision`` (what the runner did with it, one per frame) ; ``Event``
for every state change, fault, reconnect and calibration step. All are frozen; arrays are
read-only numpy with the documented shape. ``to_dict`` gives the JSON form the session log
writes (``decisions.jsonl``, ``events.jsonl``), ``from_dict`` reads it back.

A ``SessionSink`` receives everything the runner sees, in order: the session log and the
rerun view are two sinks. A sink must never block the control loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from drivers.errors import FrameLogError

STATES = ("calibrating", "fitting", "driving", "avoiding", "learning", "stopped", "fault")


def _ro(a, dtype=np.float64) -> np.ndarray:
    arr = np.array(a, dtype=dtype)
    arr.setflags(write=False)
    return arr


_KINDS = {  # what a record's JSON form may hold in a field (``from_dict`` checks it)
    "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool),
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "string": lambda v: isinstance(v, str),
    "boolean": lambda v: isinstance(v, bool),
    "object": lambda v: isinstance(v, dict),
    "list of objects": lambda v: isinstance(v, list) and all(isinstance(x, dict) for x in v),
    "list of numbers": lambda v: (
        isinstance(v, list) and all(x is None or _KINDS["number"](x) for x in v)
    ),
}


def _checked(d: Any, fields: dict[str, str], *, exact: bool = False) -> dict[str, Any]:
    """``d``, a record's JSON form, with each of ``fields`` (key -> kind, ``"?"`` after
    it: may be null, ``"-"`` before the kind: may be absent) present and of its kind;
    ``exact``: no other keys. Else a ``FrameLogError`` naming the key and what it holds."""
    if not isinstance(d, dict):
        raise FrameLogError(f"expected a JSON object, got {_brief(d)}")
    for key, kind in fields.items():
        optional, nullable, kind = kind.startswith("-"), kind.endswith("?"), kind.strip("-?")
        if key not in d:
            if optional:
                continue
            raise FrameLogError(f"missing key {key!r}")
        v = d[key]
        if not ((nullable and v is None) or _KINDS[kind](v)):
            a = "an" if kind[0] in "aeiou" else "a"
            raise FrameLogError(
                f"{key}: expected {'null or ' * nullable}{a} {kind}, got {_brief(v)}"
            )
    if exact and (extra := sorted(set(d) - set(fields))):
        raise FrameLogError(f"unknown key {extra[0]!r}")
    return d


def _nan_for_null(d: dict[str, Any], keys: tuple[str, ...]) -> dict[str, Any]:
    """JSON has no NaN: the session log writes one as null, and it reads back as NaN."""
    return {**d, **{k: float("nan") for k in keys if d.get(k) is None}}


def _brief(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


@dataclass(frozen=True, eq=False)
class Detection:
    """What one sensor's detector made of one frame.

    Attributes
    ----------
    sensor : str
    t_s : float
        The frame's time (the session clock: monotonic, simulated or recorded).
    seq : int
        The frame's sequence number in the session (all sensors counted together).
    probability : float
        Frame-level deviation probability, ``1 - p`` with ``p`` the frame's planar p-value.
    is_deviation : bool
        The detector's frame-level decision at its target false-positive rate.
    zone_probability : float64 (9,)
        Per-zone deviation probability (the policy steers by these).
    log_likelihood : float
        Log-likelihood of the frame under the surface model.
    zone_log_likelihood : float64 (9,)
    model_hash : str
        SHA-256 (hex, first 16 characters) of the model that scored the frame.
    range_m : float
        The detection range (one-way, along each zone's line of sight) of that model.
    log_p_value : float
        Natural log of the frame's planar p-value with its lower tail modelled (below
        ``1/(n+1)``; ``robot_app.detection.tail``): what the budgeted decision
        accumulates. NaN in logs written before it existed.
    located : tuple of ``robot_app.detection.locate.Located``
        Each zone whose histogram departs from the floor template: its kind (``object``,
        ``missing``), one-way range and uncertainty. Empty when the frame is not a
        deviation, the detector has no template (a loaded model) or nothing departs.
        Optional in the log (older logs).
    """

    sensor: str
    t_s: float
    seq: int
    probability: float
    is_deviation: bool
    zone_probability: np.ndarray
    log_likelihood: float
    zone_log_likelihood: np.ndarray
    model_hash: str
    range_m: float
    log_p_value: float = float("nan")
    located: tuple = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "located", tuple(self.located))
        object.__setattr__(self, "zone_probability", _ro(self.zone_probability))
        object.__setattr__(self, "zone_log_likelihood", _ro(self.zone_log_likelihood))

    def to_dict(self) -> dict[str, Any]:
        return {
            "sensor": self.sensor,
            "t_s": self.t_s,
            "seq": self.seq,
            "probability": self.probability,
            "is_deviation": self.is_deviation,
            "zone_probability": self.zone_probability.tolist(),
            "log_likelihood": self.log_likelihood,
            "zone_log_likelihood": self.zone_log_likelihood.tolist(),
            "model_hash": self.model_hash,
            "range_m": self.range_m,
            "log_p_value": self.log_p_value,
            "located": [loc.to_dict() for loc in self.located],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Detection:
        from robot_app.detection.locate import Located

        d = dict(
            _checked(
                d,
                {
                    "sensor": "string",
                    "t_s": "number",
                    "seq": "integer",
                    "probability": "number?",
                    "is_deviation": "boolean",
                    "zone_probability": "list of numbers",
                    "log_likelihood": "number?",
                    "zone_log_likelihood": "list of numbers",
                    "model_hash": "string",
                    "range_m": "number",
                    "log_p_value": "-number?",
                    "located": "-list of objects",
                },
                exact=True,
            )
        )
        try:
            d["located"] = tuple(Located.from_dict(x) for x in d.get("located", []))
        except (KeyError, TypeError, ValueError) as err:
            raise FrameLogError(
                f"located: expected zone, kind, range_m, sigma_m, bin, z: {err}"
            ) from err
        return cls(**_nan_for_null(d, ("probability", "log_likelihood", "log_p_value")))


@dataclass(frozen=True)
class Command:
    """The policy's output: velocities and why. ``state`` is one of ``STATES``."""

    v_mps: float
    omega_radps: float
    state: str
    reason: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "v_mps": self.v_mps,
            "omega_radps": self.omega_radps,
            "state": self.state,
            "reason": self.reason,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Command:
        fields = {
            "v_mps": "number?",
            "omega_radps": "number?",
            "state": "string",
            "reason": "string",
        }
        d = dict(_checked(d, fields, exact=True))
        if d["state"] not in STATES:
            raise FrameLogError(f"state: expected one of {', '.join(STATES)}, got {d['state']!r}")
        return cls(**_nan_for_null(d, ("v_mps", "omega_radps")))


@dataclass(frozen=True)
class Decision:
    """One line of ``decisions.jsonl``: the command the runner sent after a frame.

    ``detections`` maps sensor name to that sensor's latest ``Detection``; ``pose`` is the
    simulator's true pose ``(x_m, y_m, yaw_rad)`` (None on the robot), ``odometry`` the
    base's integrated pose when it has one.
    """

    t_s: float
    seq: int
    sensor: str
    command: Command
    detections: dict[str, Detection]
    pose: tuple[float, float, float] | None = None
    odometry: tuple[float, float, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "t_s": self.t_s,
            "seq": self.seq,
            "sensor": self.sensor,
            "state": self.command.state,
            "command": self.command.to_dict(),
            "sensors": {k: v.to_dict() for k, v in self.detections.items()},
            "pose": None if self.pose is None else list(self.pose),
            "odometry": None if self.odometry is None else list(self.odometry),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Decision:
        """The JSON form back; a ``FrameLogError`` names a missing key or a wrong type."""
        fields = {"t_s": "number", "seq": "integer", "sensor": "string", "command": "object"}
        fields |= {
            "sensors": "object",
            "pose": "-list of numbers?",
            "odometry": "-list of numbers?",
        }
        _checked(d, fields)
        for key in ("pose", "odometry"):
            if d.get(key) is not None and len(d[key]) != 3:
                raise FrameLogError(f"{key}: expected [x_m, y_m, yaw_rad], got {_brief(d[key])}")
        try:
            command = Command.from_dict(d["command"])
        except FrameLogError as err:
            raise FrameLogError(f"command: {err}") from err
        detections = {}
        for k, v in d["sensors"].items():
            try:
                detections[k] = Detection.from_dict(v)
            except FrameLogError as err:
                raise FrameLogError(f"sensors.{k}: {err}") from err
        return cls(
            t_s=d["t_s"],
            seq=d["seq"],
            sensor=d["sensor"],
            command=command,
            detections=detections,
            pose=None if d.get("pose") is None else tuple(d["pose"]),
            odometry=None if d.get("odometry") is None else tuple(d["odometry"]),
        )

    def same_decision(self, other: Decision, tol: float = 1e-9) -> bool:
        """Equal command, state, probabilities and deviation flags (what ``replay --check``
        compares)."""
        return self.difference(other, tol) is None

    def difference(self, other: Decision, tol: float = 1e-9) -> str | None:
        """What differs between this decision (as recorded) and ``other`` (as replayed),
        the first thing in the order frame, command, sensors, probabilities, deviation
        flags; None when nothing does."""
        a, b = self, other

        def cmd(d: Decision) -> str:
            c = d.command
            return f"{c.state} v={c.v_mps:.3f} w={c.omega_radps:.3f} ({c.reason})"

        if (a.seq, a.sensor) != (b.seq, b.sensor):
            return (
                f"recorded the frame seq {a.seq} of {a.sensor}, replayed seq {b.seq} of {b.sensor}"
            )
        ca, cb = a.command, b.command
        if ca.state != cb.state or ca.reason != cb.reason:
            return f"recorded {cmd(a)}, replayed {cmd(b)}"
        if not (_close(ca.v_mps, cb.v_mps, tol) and _close(ca.omega_radps, cb.omega_radps, tol)):
            return (
                f"the command ({ca.state}): recorded v={ca.v_mps:.6g} w={ca.omega_radps:.6g}, "
                f"replayed v={cb.v_mps:.6g} w={cb.omega_radps:.6g}"
            )
        if a.detections.keys() != b.detections.keys():
            return (
                f"the sensors with detections: recorded {sorted(a.detections)}, "
                f"replayed {sorted(b.detections)}"
            )
        for name, d in a.detections.items():
            e = b.detections[name]
            if not _close(d.log_p_value, e.log_p_value, 1e-6 * max(1.0, abs(d.log_p_value))):
                return (
                    f"{name}'s log p-value: recorded {d.log_p_value:.9g}, replayed "
                    f"{e.log_p_value:.9g}; the command is the same, {cmd(a)}"
                )
            if not _close(d.probability, e.probability, tol):
                return (
                    f"{name}'s probability: recorded {d.probability:.9g}, replayed "
                    f"{e.probability:.9g} (by {abs(d.probability - e.probability):.3g}); "
                    f"the command is the same, {cmd(a)}"
                )
            za, zb = d.zone_probability, e.zone_probability
            if za.shape != zb.shape:
                return f"{name}'s zone probabilities: recorded {za.size}, replayed {zb.size}"
            gap = np.where(np.isnan(za) & np.isnan(zb), 0.0, np.abs(za - zb))
            gap = np.where(np.isnan(gap), np.inf, gap)  # one NaN, the other not
            if (gap > tol).any():
                zones = np.flatnonzero(gap > tol)
                z = int(np.argmax(gap))
                return (
                    f"{name}'s zone probabilities, zone(s) {', '.join(map(str, zones))}: zone "
                    f"{z} recorded {za[z]:.9g}, replayed {zb[z]:.9g} (by {gap[z]:.3g}); "
                    f"the command is the same, {cmd(a)}"
                )
            if bool(d.is_deviation) != bool(e.is_deviation):
                return (
                    f"{name}'s is_deviation: recorded {bool(d.is_deviation)}, replayed "
                    f"{bool(e.is_deviation)}; the command is the same, {cmd(a)}"
                )
        return None


def _close(a: float, b: float, tol: float) -> bool:
    """Within ``tol``; two NaNs are equal (a NaN the log wrote as null is the same NaN)."""
    return abs(a - b) <= tol or (a != a and b != b)


@dataclass(frozen=True)
class Event:
    """A state change, fault, reconnect or calibration step (one line of ``events.jsonl``).

    ``kind`` is a short word: ``state``, ``fault``, ``disconnect``, ``reconnect``,
    ``stale``, ``calibration``, ``model``, ``collision``, ``fall``, ``bump``, ``info``.
    """

    t_s: float
    kind: str
    message: str
    data: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"t_s": self.t_s, "kind": self.kind, "message": self.message, "data": self.data}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Event:
        fields = {"t_s": "number", "kind": "string", "message": "string", "data": "-object?"}
        _checked(d, fields)
        return cls(d["t_s"], d["kind"], d["message"], dict(d.get("data") or {}))


class SessionSink(Protocol):
    """Receives what the runner sees, in order. Implementations: the session log
    (``robot_app.logbook``) and the rerun view (``robot_app.viz``).

    ``start`` gets the session's description: ``{"mode": "sim"|"robot"|"replay",
    "sensors": [{"name", "roll_deg", "yaw_deg", "pitch_deg", "position", "range_m"}],
    "world": World | None, "config": dict}``. ``pose`` is the robot's pose in the world
    frame (x_m, y_m, yaw_rad) at time ``t_s`` (true pose in sim, odometry on the robot).
    ``model`` is called once per fitted or loaded model with the sensor name, the model
    object and a summary dict (component count, estimated false-positive rate, range).
    A sink may also have ``local_map(t_s, read)`` (the runner calls it after each
    frame's decision only on sinks that have it): ``read()`` gives the policy's local
    map then, ``(x, y, kinds, age_s)`` in the robot frame (``LocalMap.in_robot_frame``);
    call it only when the map is wanted (it reads the policy as it is when called).
    """

    def start(self, info: dict[str, Any]) -> None: ...

    def frame(self, seq: int, frame: Any) -> None: ...

    def detection(self, det: Detection, frame: Any, model: Any) -> None: ...

    def decision(self, dec: Decision) -> None: ...

    def event(self, ev: Event) -> None: ...

    def pose(self, t_s: float, pose: tuple[float, float, float]) -> None: ...

    def model(self, sensor: str, model: Any, summary: dict[str, Any]) -> None: ...

    def close(self) -> None: ...
