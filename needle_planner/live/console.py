"""Requests from a browser console (Foxglove's client publish): a JSON object in the scenario
file's form (EXAMPLE; obstacles as `"obstacles": [{"vertices": [[x, y], ...]}]`), checked
exactly as a scenario file and a WaypointList are, no ROS.

`parse_console_request` runs io.scenario.parse_scenario (keys and types, each error naming its
key) and then search.validate.validate_request (values and the request limits), the checks the
planner applies to any request: what fails gets its reason back, and nothing of it is sent on.
A file path (`calibration`), cost weights and the mode are not the console's to set (the
planner's parameters are): they are unknown keys here. The message is bounded before it is
read (MOST_BYTES, and JSON nesting).
"""

from __future__ import annotations

import json
import math

from needle_planner.io.scenario import parse_scenario
from needle_planner.model.limits import RequestLimits
from needle_planner.model.plan import InputError, PlanRequest
from needle_planner.model.yaml_files import shown_key
from needle_planner.search.validate import validate_request

# The channel's topic and schema name, as a Foxglove client advertises them.
TOPIC = "/needle/request"
SCHEMA_NAME = "needle.ConsoleRequest"
KEYS = ("needle", "entry", "waypoints", "obstacles", "margin")
# The largest message read (bytes): 100 obstacles of 100 vertices in 3D as JSON are ~700 kB.
MOST_BYTES = 1 << 20

# A request as the layout's Publish panel starts from.
EXAMPLE = {"needle": {"min_radius": 0.03},
           "entry": {"position": [0.0, 0.0], "direction": [1.0, 0.0]},
           "waypoints": [[0.02, 0.003], [0.04, 0.006]], "margin": 0.001}
_POINT = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 3}
# The JSON schema advertised with the channel (what Foxglove's Publish panel shows).
SCHEMA = {
    "title": SCHEMA_NAME,
    "description": "A planning request: entry, waypoints, obstacles, min radius, margin (SI)",
    "type": "object",
    "properties": {
        "needle": {"type": "object", "properties": {"min_radius": {"type": "number"}},
                   "required": ["min_radius"]},
        "entry": {"type": "object", "properties": {"position": _POINT, "direction": _POINT},
                  "required": ["position", "direction"]},
        "waypoints": {"type": "array", "items": _POINT},
        "obstacles": {"type": "array", "items": {
            "type": "object", "properties": {"vertices": {"type": "array", "items": _POINT}},
            "required": ["vertices"]}},
        "margin": {"type": "number"},
    },
    "required": ["needle", "entry", "waypoints"],
    "additionalProperties": False,
}


def parse_console_request(data: bytes, limits: RequestLimits | None = None) -> PlanRequest:
    """The request in a console message (UTF-8 JSON); InputError naming what is wrong."""
    if len(data) > MOST_BYTES:
        raise InputError(f"request: {len(data)} bytes, beyond the {MOST_BYTES} a request may have")
    try:
        message = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as error:
        raise InputError(f"request: not UTF-8 ({error.reason} at byte {error.start})") from None
    except json.JSONDecodeError as error:
        raise InputError(f"request: not JSON ({error.msg} at line {error.lineno} column "
                         f"{error.colno})") from None
    except (RecursionError, ValueError) as error:  # nesting too deep, an integer too long
        raise InputError(f"request: not readable as JSON ({type(error).__name__})") from None
    if isinstance(message, dict):
        for key in message:
            if key not in KEYS:
                raise InputError(f"{shown_key(key)}: unknown key (a console request has "
                                 f"{', '.join(KEYS)})")
    request = parse_scenario(message).request
    validate_request(request, limits)
    return request


class RequestPacer:
    """A console's requests sent `interval` s apart at the soonest, the latest winning (a
    waypoint dragged ends where it was let go): `offer` says whether a request goes now, else
    it waits in place of any waiting; `due` hands out the waiting one once the interval has
    passed since the one before. The caller serialises the calls (a lock)."""

    def __init__(self, interval: float) -> None:
        self.interval = interval
        self.waiting: PlanRequest | None = None
        self.sent_at = -math.inf  # s, when the latest request went

    def offer(self, request: PlanRequest, now: float) -> tuple[bool, bool]:
        """(whether `request` goes now, whether it replaced a waiting one)."""
        if now - self.sent_at >= self.interval:
            self.sent_at, self.waiting = now, None  # nothing older goes after it
            return True, False
        replaced, self.waiting = self.waiting is not None, request
        return False, replaced

    def due(self, now: float) -> PlanRequest | None:
        """The waiting request, if the interval has passed since the one before."""
        if self.waiting is None or now - self.sent_at < self.interval:
            return None
        request, self.waiting, self.sent_at = self.waiting, None, now
        return request
