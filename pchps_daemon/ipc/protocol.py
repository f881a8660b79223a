"""The control socket's protocol: versioned JSON lines with request ids. Pure (no sockets, no clock).

One request per line, one reply per request, in order::

    -> {"v": 1, "id": 7, "op": "param.set", "args": {"name": "cycle.hold_time_s", "value": 1.5}}
    <- {"v": 1, "id": 7, "ok": true, "result": {...}}
    <- {"v": 1, "id": 7, "ok": false, "error": {"code": "out_of_range", "message": "..."}}

A request line is at most :data:`MAX_REQUEST_BYTES` bytes. Anything else -- not UTF-8, not JSON, not an
object, nested too deep, a wrong version, an unknown op, a missing or mistyped argument -- gets an error
reply that names the problem (and the request id when one could be read). The server closes a connection
after :data:`MAX_PROTOCOL_ERRORS` such errors in a row.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

from ..errors import ProtocolError

PROTOCOL_VERSION = 1
MAX_REQUEST_BYTES = 8192
"""A request line longer than this is refused unread (requests are small; replies may be larger)."""
MAX_DEPTH = 8
"""Deepest JSON nesting a request may have (the real ones need 3)."""
MAX_PROTOCOL_ERRORS = 5
"""Protocol errors in a row after which the server closes the connection."""
MAX_ID_CHARS = 64

# op -> {argument: (accepted types, required)}; "number" accepts int and float but not bool
_NUM = "number"
OPS: dict[str, dict[str, tuple[Any, bool]]] = {
    "hello": {"client": (str, False)},
    "status": {},
    "stop": {},
    "reset": {},
    "cycle.start": {"condition": (int, False)},
    "cycle.stop": {},
    "cycle.return": {},
    "jog.start": {"direction": (str, True), "speed_mm_s": (_NUM, False), "distance_mm": (_NUM, False)},
    "jog.renew": {},
    "jog.stop": {},
    "param.list": {},
    "param.get": {"name": (str, True)},
    "param.set": {"name": (str, True), "value": ((int, float, str, bool, list), True)},
    "record.fetch": {"since": (int, False), "max_rows": (int, False)},
    "can.start": {},
    "can.fetch": {},
    "can.stop": {},
}
"""Every request the daemon understands, and the arguments each takes."""

MUTATING = frozenset({"stop", "reset", "cycle.start", "cycle.return", "cycle.stop", "jog.start", "jog.stop",
                      "param.set"})
"""Requests that change something: audit-logged with peer, old, new and result before they take effect."""


@dataclass(frozen=True, slots=True)
class Request:
    id: int | str
    op: str
    args: dict[str, Any] = field(default_factory=dict)


class RequestError(ProtocolError):
    """A request that cannot be served; ``code`` is machine-readable, the message says what and why."""

    def __init__(self, code: str, message: str, req_id: int | str | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.req_id = req_id


def _depth(obj: Any, limit: int) -> int:
    """Nesting depth of a decoded JSON value, giving up (returning > limit) once past ``limit``."""
    stack: list[tuple[Any, int]] = [(obj, 1)]
    deepest = 0
    while stack:
        o, d = stack.pop()
        if d > limit:
            return d
        deepest = max(deepest, d)
        if isinstance(o, dict):
            stack.extend((v, d + 1) for v in o.values())
        elif isinstance(o, list):
            stack.extend((v, d + 1) for v in o)
    return deepest


def _type_ok(value: Any, accepted: Any) -> bool:
    if accepted == _NUM:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if accepted is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(accepted, tuple):
        return isinstance(value, accepted)
    return isinstance(value, accepted)


def _type_name(accepted: Any) -> str:
    if accepted == _NUM:
        return "a number"
    if isinstance(accepted, tuple):
        return "a number, text, true/false or a list"
    return {int: "a whole number", str: "text", bool: "true or false"}.get(accepted, str(accepted))


def parse_request(line: bytes) -> Request:
    """Decode and check one request line (without its newline); raises :class:`RequestError`."""
    if len(line) > MAX_REQUEST_BYTES:
        raise RequestError("too_large", f"request of {len(line)} bytes is too large; limit {MAX_REQUEST_BYTES}")
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RequestError("bad_encoding", f"request is not UTF-8 (byte {exc.start})") from None
    if not text.strip():
        raise RequestError("empty", "empty request line")
    try:
        obj = json.loads(text)
    except RecursionError:
        raise RequestError("too_deep", f"JSON nested deeper than {MAX_DEPTH} levels") from None
    except ValueError as exc:
        raise RequestError("bad_json", f"not valid JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise RequestError("bad_request", f"a request must be a JSON object, got {type(obj).__name__}")
    if _depth(obj, MAX_DEPTH) > MAX_DEPTH:
        raise RequestError("too_deep", f"JSON nested deeper than {MAX_DEPTH} levels")
    rid = obj.get("id")
    good_id = (isinstance(rid, int) and not isinstance(rid, bool)) or (isinstance(rid, str) and
                                                                      len(rid) <= MAX_ID_CHARS)
    if not good_id:
        raise RequestError("bad_request", f"'id' must be a whole number or text of at most {MAX_ID_CHARS} "
                           f"characters, got {rid!r:.80}")
    assert isinstance(rid, (int, str))
    unknown = sorted(set(obj) - {"v", "id", "op", "args"})
    if unknown:
        raise RequestError("bad_request", f"unknown field '{unknown[0]:.40}'; allowed: v, id, op, args", rid)
    v = obj.get("v")
    if v != PROTOCOL_VERSION or isinstance(v, bool):
        raise RequestError("bad_version", f"protocol version {v!r:.40} is not supported; this daemon speaks "
                           f"v{PROTOCOL_VERSION}", rid)
    op = obj.get("op")
    if not isinstance(op, str):
        raise RequestError("bad_request", f"'op' must be text, got {op!r:.40}", rid)
    schema = OPS.get(op)
    if schema is None:
        raise RequestError("unknown_op", f"unknown op '{op:.40}'; known: {', '.join(OPS)}", rid)
    args = obj.get("args", {})
    if not isinstance(args, dict):
        raise RequestError("bad_args", f"'args' must be an object, got {type(args).__name__}", rid)
    for name in args:
        if name not in schema:
            allowed = ", ".join(schema) or "none"
            raise RequestError("bad_args", f"{op}: unknown argument '{name!s:.40}'; allowed: {allowed}", rid)
    for name, (accepted, required) in schema.items():
        if name not in args:
            if required:
                raise RequestError("bad_args", f"{op}: argument '{name}' is required", rid)
            continue
        if not _type_ok(args[name], accepted):
            raise RequestError("bad_args", f"{op}: argument '{name}' must be {_type_name(accepted)}, "
                               f"got {args[name]!r:.60}", rid)
    return Request(rid, op, args)


def encode(obj: dict[str, Any]) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_default).encode() + b"\n"


def _default(o: Any) -> Any:
    if hasattr(o, "item"):  # numpy scalars
        return o.item()
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def reply_ok(req_id: int | str | None, result: Any) -> bytes:
    obj = {"v": PROTOCOL_VERSION, "id": req_id, "ok": True, "result": result}
    try:
        return encode(obj)  # fast path: no NaN or infinity anywhere
    except ValueError:
        obj["result"] = _finite(result)
        return encode(obj)


def reply_error(req_id: int | str | None, code: str, message: str) -> bytes:
    return encode({"v": PROTOCOL_VERSION, "id": req_id, "ok": False, "error": {"code": code, "message": message}})


def make_request(req_id: int | str, op: str, args: dict[str, Any] | None = None) -> bytes:
    obj: dict[str, Any] = {"v": PROTOCOL_VERSION, "id": req_id, "op": op}
    if args:
        obj["args"] = args
    return encode(obj)


def _finite(obj: Any) -> Any:
    """NaN and infinities become null (JSON has neither)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj
