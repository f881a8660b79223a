"""What each control-socket request does: the daemon side of ``pchps``, without sockets.

Talks to the control loop only through :meth:`Daemon.request` (the core's request deque, answered at the
next cycle start) and read-only snapshots (:meth:`Daemon.status`, the telemetry ring). Calls are
serialised by one lock, so at most one request per daemon waits on the loop at any time, and a client can
never queue more than that. Status snapshots are cached for :data:`STATUS_MAX_AGE_S`, so any number of
clients asking for status as often as they like cost the daemon ten snapshots a second.

Motion has one owner at a time: the client (uid/pid) that started the running cycle or jog. Another
client asking to start either gets ``busy, owned by uid U pid P``. Stop and reset are anyone's.
"""

from __future__ import annotations

import base64
import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import __version__
from ..core.cycle import TELEMETRY_FIELDS
from ..core.model import Stage
from ..core.sequencer import JogRequest
from ..errors import ConfigError
from .audit import AuditLog, Peer
from .cantap import CanTap
from .params import ParamStore, live_part
from .protocol import PROTOCOL_VERSION, Request, RequestError

if TYPE_CHECKING:
    from ..runtime.daemon import Daemon

STATUS_MAX_AGE_S = 0.1
"""A status snapshot costs ~2 ms of interpreter time (loop percentiles): at most ten a second."""
MAX_ROWS_PER_FETCH = 4000
"""Telemetry rows per record.fetch reply (4000 x 12 float64 = 384 kB, about 512 kB base64)."""


class Owner:
    def __init__(self, peer: Peer, kind: str) -> None:
        self.peer = peer
        self.kind = kind  # "cycle" | "jog"
        self.connected = True

    def as_dict(self) -> dict[str, Any]:
        return {"uid": self.peer.uid, "pid": self.peer.pid, "kind": self.kind, "connected": self.connected}


class Service:
    def __init__(self, daemon: Daemon, store: ParamStore, audit: AuditLog | None = None) -> None:
        self.daemon = daemon
        self.store = store
        self.audit = audit or AuditLog()
        self.owner: Owner | None = None
        self._lock = threading.Lock()
        self._status: dict[str, Any] | None = None
        self._status_t = 0.0
        self.handled = 0
        self._params: dict[str, Any] | None = None
        self.tap: CanTap | None = None
        self.tap_peer: Peer | None = None

    # -- entry points (server threads) -------------------------------------------------------------
    def handle(self, peer: Peer, req: Request) -> Any:
        """Serve one parsed request; returns the result or raises RequestError."""
        fn = getattr(self, "op_" + req.op.replace(".", "_"))
        with self._lock:
            self.handled += 1
            return fn(peer, req.args)

    def disconnected(self, peer: Peer) -> None:
        """A client went away: its jog stops at once (the lease would stop it anyway, later); a cycle it
        started runs on, still owned (marked disconnected) until it is back in idle."""
        with self._lock:
            if self.tap is not None and self.tap_peer == peer:
                self._close_tap()
            own = self.owner
            if own is None or own.peer != peer:
                return
            own.connected = False
            if own.kind != "jog":
                return  # a cycle runs on to its end (anyone may stop it); ownership ends in idle
            if self.daemon.core.seq.stage is Stage.JOG:
                self.audit.record("request", peer, "jog.stop", what="jog", result="client disconnected")
                _, msg = self.daemon.request("jog_stop")
                self.audit.record("result", peer, "jog.stop", what="jog", result=msg)
            self.owner = None

    # -- helpers ------------------------------------------------------------------------------------
    def _loop(self, kind: str, condition: int | None = None, data: object = None) -> tuple[bool, str]:
        return self.daemon.request(kind, condition, data=data)

    def _motion_free(self) -> bool:
        """Release ownership when its motion is over (back in idle)."""
        own = self.owner
        if own is None:
            return True
        if self.daemon.core.seq.stage is Stage.IDLE:
            self.owner = None
            return True
        return False

    def _claim(self, peer: Peer, what: str) -> None:
        if self._motion_free():
            return
        own = self.owner
        assert own is not None
        if own.peer == peer:
            return
        gone = "" if own.connected else ", disconnected"
        raise RequestError("busy", f"{what} refused: busy, owned by uid {own.peer.uid}/pid {own.peer.pid} "
                           f"({own.kind}{gone})")

    def _change(self, peer: Peer, op: str, what: str, kind: str, *, old: Any = None, new: Any = None,
                condition: int | None = None, data: object = None) -> str:
        self.audit.record("request", peer, op, what=what, old=old, new=new)
        ok, msg = self._loop(kind, condition, data)
        self.audit.record("result", peer, op, what=what, old=old, new=new, result=("ok: " if ok else "refused: ")
                          + msg)
        if not ok:
            raise RequestError("refused", msg)
        return msg

    def status(self) -> dict[str, Any]:
        now = time.monotonic()
        if self._status is None or now - self._status_t > STATUS_MAX_AGE_S:
            s = dict(self.daemon.status())
            s["owner"] = self.owner.as_dict() if self.owner else None
            s["pending_params"] = self.daemon.core.pending_cfg is not None
            s["telemetry_index"] = self.daemon.telemetry.n
            self._status, self._status_t = s, now
        return self._status

    # -- ops ----------------------------------------------------------------------------------------
    def op_hello(self, peer: Peer, args: dict[str, Any]) -> Any:
        return {"protocol": PROTOCOL_VERSION, "daemon": __version__, "peer": {"uid": peer.uid, "pid": peer.pid}}

    def op_status(self, peer: Peer, args: dict[str, Any]) -> Any:
        self._motion_free()
        return self.status()

    def op_stop(self, peer: Peer, args: dict[str, Any]) -> Any:
        stage = self.daemon.core.seq.stage
        if stage is Stage.IDLE:
            return {"message": "nothing to stop: the press is idle"}
        return {"message": self._change(peer, "stop", f"controlled stop from {stage.name.lower()}", "stop")}

    def op_reset(self, peer: Peer, args: dict[str, Any]) -> Any:
        latched = [f.code.name.lower() for f in self.daemon.core.sup.latched.values()]
        return {"message": self._change(peer, "reset", "clear latched faults", "reset", old=latched, new=[]),
                "cleared": latched}

    def op_cycle_start(self, peer: Peer, args: dict[str, Any]) -> Any:
        self._claim(peer, "cycle start")
        cond = args.get("condition")
        msg = self._change(peer, "cycle.start", f"cycle, condition {cond if cond is not None else 'default'}",
                           "start", condition=cond)
        self.owner = Owner(peer, "cycle")
        return {"message": msg}

    def op_cycle_return(self, peer: Peer, args: dict[str, Any]) -> Any:
        self._claim(peer, "return stroke")
        msg = self._change(peer, "cycle.return", "return stroke to the top", "return")
        self.owner = Owner(peer, "cycle")
        return {"message": msg}

    def op_cycle_stop(self, peer: Peer, args: dict[str, Any]) -> Any:
        stage = self.daemon.core.seq.stage
        if stage is Stage.IDLE:
            return {"message": "no cycle running: the press is idle"}
        return {"message": self._change(peer, "cycle.stop", f"stop the cycle in {stage.name.lower()}", "stop")}

    def op_jog_start(self, peer: Peer, args: dict[str, Any]) -> Any:
        direction = {"down": 1, "up": -1}.get(args["direction"])
        if direction is None:
            raise RequestError("bad_args", f"jog.start: direction {args['direction']!r:.20} is not allowed; "
                               "expected up or down")
        self._claim(peer, "jog")
        speed = args.get("speed_mm_s")
        dist = args.get("distance_mm")
        req = JogRequest(direction, None if speed is None else float(speed) / 1e3,
                         None if dist is None else float(dist) / 1e3)
        what = f"jog {args['direction']}" + (f" {speed} mm/s" if speed is not None else "") + \
            (f" {dist} mm" if dist is not None else "")
        msg = self._change(peer, "jog.start", what, "jog", data=req)
        self.owner = Owner(peer, "jog")
        return {"message": msg, "lease_s": self.daemon.core.cfg.jog.lease_s}

    def op_jog_renew(self, peer: Peer, args: dict[str, Any]) -> Any:
        own = self.owner
        if own is None or own.peer != peer or own.kind != "jog":
            raise RequestError("refused", "no jog of yours is running")
        ok, msg = self._loop("jog_renew")
        if not ok:
            self._motion_free()
            raise RequestError("refused", msg)
        return {"y_mm": round(self.daemon.meas.y * 1e3, 4)}

    def op_jog_stop(self, peer: Peer, args: dict[str, Any]) -> Any:
        if self.daemon.core.seq.stage is not Stage.JOG:
            return {"message": "no jog running", "reason": self.daemon.core.seq.jog_end_reason}
        return {"message": self._change(peer, "jog.stop", "release the jog", "jog_stop")}

    def op_param_list(self, peer: Peer, args: dict[str, Any]) -> Any:
        if self._params is None:  # cached until the next accepted change: a list is ~150 rows
            self._params = {"params": self.store.list()}
        return self._params

    def op_param_get(self, peer: Peer, args: dict[str, Any]) -> Any:
        try:
            return self.store.row(args["name"])
        except ConfigError as exc:
            raise RequestError("unknown_param", str(exc)) from None

    def op_param_set(self, peer: Peer, args: dict[str, Any]) -> Any:
        name, value = args["name"], args["value"]
        try:
            cfg, old, new = self.store.prepare(name, value)
        except ConfigError as exc:
            code = "out_of_range" if "out of range" in str(exc) else "bad_value"
            if "unknown parameter" in str(exc) or "config file" in str(exc):
                code = "unknown_param" if "unknown" in str(exc) else "refused"
            self.audit.record("request", peer, "param.set", what=name, new=value, result=f"refused: {exc}")
            raise RequestError(code, str(exc)) from None
        when = self.store.row(name)["applies"]
        self.audit.record("request", peer, "param.set", what=name, old=old, new=new)
        try:
            where = self.store.commit(name, cfg, new)
            self._params = None
        except ConfigError as exc:
            self.audit.record("result", peer, "param.set", what=name, old=old, new=new, result=f"refused: {exc}")
            raise RequestError("persist_failed", str(exc)) from None
        if when == "standstill":
            ok, msg = self._loop("config", data=live_part(cfg, self.daemon.core.cfg))
            if not ok:
                result = f"persisted, not applied: {msg}"
                self.audit.record("result", peer, "param.set", what=name, old=old, new=new, result=result)
                raise RequestError("refused", result)
        else:
            msg = "applies at the next daemon start"
        self.audit.record("result", peer, "param.set", what=name, old=old, new=new, result=msg)
        return {"name": name, "old": old, "new": new, "applies": msg, "persisted": where or None}

    def op_record_fetch(self, peer: Peer, args: dict[str, Any]) -> Any:
        tel = self.daemon.telemetry
        n = tel.n
        since = args.get("since")
        if since is None or since > n:
            since = n
        if since < 0:
            raise RequestError("bad_args", f"record.fetch: since {since} is not allowed; expected >= 0")
        max_rows = min(MAX_ROWS_PER_FETCH, max(1, int(args.get("max_rows", MAX_ROWS_PER_FETCH))))
        oldest = max(0, n - tel.rows + 64)  # keep clear of the row the loop is overwriting
        start = max(since, oldest)
        end = min(n, start + max_rows)
        idx = np.arange(start, end) % tel.rows
        rows = np.ascontiguousarray(tel.buf[idx], dtype="<f8")
        return {"fields": list(TELEMETRY_FIELDS), "start": start, "next": end, "lost": start - since,
                "rows": int(end - start), "period_s": self.daemon.cfg.loop.period_s,
                "data": base64.b64encode(rows.tobytes()).decode("ascii")}

    # -- raw bus recording ----------------------------------------------------------------------------
    def op_can_start(self, peer: Peer, args: dict[str, Any]) -> Any:
        if self.tap is not None:
            p = self.tap_peer
            raise RequestError("busy", f"a CAN recording is running (uid {p.uid}/pid {p.pid})" if p else
                               "a CAN recording is running")
        bus = self.daemon.cfg.bus
        self.tap = CanTap(bus.interface, bus.channel)
        self.tap_peer = peer
        return {"interface": bus.interface, "channel": bus.channel}

    def op_can_fetch(self, peer: Peer, args: dict[str, Any]) -> Any:
        if self.tap is None or self.tap_peer != peer:
            raise RequestError("refused", "no CAN recording of yours is running (can.start first)")
        return self.tap.fetch()

    def op_can_stop(self, peer: Peer, args: dict[str, Any]) -> Any:
        if self.tap is None or self.tap_peer != peer:
            return {"message": "no CAN recording of yours is running"}
        tap = self.tap
        out = {"received": tap.received, "dropped": tap.dropped}
        self._close_tap()
        return out

    def _close_tap(self) -> None:
        if self.tap is not None:
            self.tap.close()
        self.tap, self.tap_peer = None, None

    def close(self) -> None:
        """Release what the service holds (a CAN tap's bus handle)."""
        with self._lock:
            self._close_tap()
