"""The protocol is pure: every malformed request becomes a RequestError naming the problem."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pchps_daemon.ipc import protocol as P
from pchps_daemon.ipc.protocol import RequestError, parse_request


def req(**kw: object) -> bytes:
    base: dict[str, object] = {"v": 1, "id": 3, "op": "status"}
    base.update(kw)
    return json.dumps({k: v for k, v in base.items() if v is not ...}).encode()


def test_a_good_request_parses() -> None:
    r = parse_request(req(op="param.set", args={"name": "cycle.hold_time_s", "value": 1.5}))
    assert (r.id, r.op, r.args) == (3, "param.set", {"name": "cycle.hold_time_s", "value": 1.5})
    assert parse_request(req(id="abc")).id == "abc"


@pytest.mark.parametrize("line, code, words", [
    (b"x" * (P.MAX_REQUEST_BYTES + 1), "too_large", "limit 8192"),
    (b"\xff\xfe{}", "bad_encoding", "UTF-8"),
    (b"   ", "empty", "empty"),
    (b"{not json", "bad_json", "not valid JSON"),
    (b"[1, 2]", "bad_request", "JSON object"),
    (b"[" * 3000 + b"]" * 3000, "too_deep", "nested deeper"),
    (json.dumps({"v": 1, "id": 1, "op": "status", "args": {"a": [[[[[[[[1]]]]]]]]}}).encode(), "too_deep", "8"),
    (req(id=None), "bad_request", "'id'"),
    (req(id=True), "bad_request", "'id'"),
    (req(id="x" * 65), "bad_request", "64"),
    (req(extra=1), "bad_request", "unknown field 'extra'"),
    (req(v=2), "bad_version", "v1"),
    (req(v=...), "bad_version", "None"),
    (req(op=5), "bad_request", "'op' must be text"),
    (req(op="launch"), "unknown_op", "unknown op 'launch'"),
    (req(args=[1]), "bad_args", "must be an object"),
    (req(op="param.get", args={}), "bad_args", "'name' is required"),
    (req(op="param.get", args={"name": 5}), "bad_args", "'name' must be text"),
    (req(op="cycle.start", args={"condition": 1.5}), "bad_args", "whole number"),
    (req(op="cycle.start", args={"condition": True}), "bad_args", "whole number"),
    (req(op="jog.start", args={"direction": "up", "speed_mm_s": "fast"}), "bad_args", "a number"),
    (req(op="status", args={"verbose": 1}), "bad_args", "unknown argument 'verbose'"),
])
def test_malformed_requests_are_refused_naming_the_problem(line: bytes, code: str, words: str) -> None:
    with pytest.raises(RequestError) as ei:
        parse_request(line)
    assert ei.value.code == code
    assert words in str(ei.value)


def test_the_request_id_is_echoed_when_it_could_be_read() -> None:
    with pytest.raises(RequestError) as ei:
        parse_request(req(id=42, op="nope"))
    assert ei.value.req_id == 42


def test_replies_are_one_json_line_without_nan() -> None:
    line = P.reply_ok(1, {"x": float("nan"), "y": [1.0, float("inf")]})
    assert line.endswith(b"\n") and line.count(b"\n") == 1
    assert json.loads(line) == {"v": 1, "id": 1, "ok": True, "result": {"x": None, "y": [1.0, None]}}
    err = json.loads(P.reply_error(None, "bad_json", "not valid JSON"))
    assert err["error"] == {"code": "bad_json", "message": "not valid JSON"}


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=2000))  # small enough for hypothesis to print (oversized lines: above)
def test_random_bytes_only_ever_raise_request_error(data: bytes) -> None:
    try:
        parse_request(data)
    except RequestError as exc:
        assert exc.code and str(exc)


json_values = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
                           lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                                      max_size=4), max_leaves=30)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(["v", "id", "op", "args", "x"]), json_values, max_size=5))
def test_random_json_objects_parse_or_are_refused(obj: dict[str, object]) -> None:
    try:
        r = parse_request(json.dumps(obj).encode())
    except RequestError:
        return
    assert r.op in P.OPS
