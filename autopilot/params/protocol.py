"""The server side of the MAVLink parameter protocol (https://mavlink.io/en/services/parameter.html).

:class:`ParamServer` answers a ground station's parameter messages from a :class:`~autopilot.params.store.
ParamStore`. Pure: the caller passes every message it received and the loop time, and sends what comes back.

* ``PARAM_REQUEST_LIST`` → every parameter as ``PARAM_VALUE`` (``param_index`` 0…n−1, ``param_count`` n),
  **streamed**: :meth:`ParamServer.tick` returns at most ``per_tick`` of them every ``interval_s`` (default 2
  per 20 ms, 100 messages/s, 3.7 kB/s: a 44-parameter list takes 0.44 s and a 100 Hz loop sends at most two per
  cycle). A new list request restarts the stream (the GCS lost it); ``PARAM_REQUEST_READ`` and ``PARAM_SET``
  answers go out at once, between the streamed ones.
* ``PARAM_REQUEST_READ`` → one ``PARAM_VALUE``: by index when ``param_index`` ≥ 0, by name when it is −1 (the
  spec's rule; pymavlink's ``param_fetch_one`` sends one or the other). An unknown name or index gets no answer
  (as ArduPilot: the GCS times out), and a STATUSTEXT saying so.
* ``PARAM_SET`` → validated by the store (:meth:`ParamStore.set`); answered with ``PARAM_VALUE`` carrying the
  new value, or the unchanged one when refused, plus a STATUSTEXT with the reason (ArduPilot answers a refused
  or read-only set the same way: the GCS sees that the value did not take). The ``param_type`` of the request
  is not used: every parameter is REAL32 (:mod:`autopilot.params.table`) and the value is read as the number
  it carries.

Addressing (the MAVLink routing rules): a message is ours when ``target_system`` is our system id or 0
(broadcast) and ``target_component`` is our component id or 0 (``MAV_COMP_ID_ALL``). pymavlink's
``param_fetch_all`` / ``param_set_send`` (and so MAVProxy's ``param fetch`` / ``param set``) use the link's
``target_system`` / ``target_component``, which MAVProxy sets from the first HEARTBEAT it hears (the vehicle's,
component 1) unless told otherwise: to reach this component MAVProxy needs its target set to our component
(``set target_component 191``, or a second link) or a broadcast (component 0). QGroundControl requests the
list of every component it sees a HEARTBEAT from, addressed to that component.

Who may change: ``PARAM_SET`` only from ``allowed_sysids`` (the ctor's; the same list as the commands'); any
other system's set is refused (the unchanged value and a STATUSTEXT). Reading (list, read) is answered for any
system: it changes nothing, and a ground station must see the values before it can be trusted with them.

Names on the wire: 16 bytes, NUL-padded when shorter, not NUL-terminated at 16 (pymavlink gives a ``str``, a
raw parser may give ``bytes``; both are read, up to the first NUL).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from auv.wire.mavlink import mavlink2, statustext_chunks
from autopilot.params.store import ParamStore, SetContext, SetResult

__all__ = ["ParamServer", "Reply", "param_name"]


def param_name(raw) -> str:
    """The parameter name of a ``param_id`` field (``str`` or ``bytes``, NUL-padded)."""
    if isinstance(raw, (bytes, bytearray)):
        raw = bytes(raw).split(b"\0", 1)[0].decode("ascii", "replace")
    return str(raw).split("\0", 1)[0].strip()


@dataclass
class Reply:
    """What one message produced: the messages to send now, and the sets tried (for the event log)."""

    messages: list = field(default_factory=list)
    sets: list[tuple[int, str, float, SetResult]] = field(default_factory=list)  # (src sysid, name, asked, result)


class ParamServer:
    """See the module docstring.

    Parameters
    ----------
    store : the values.
    system_id, component_id : ours (the addresses we answer to).
    allowed_sysids : systems whose PARAM_SET is obeyed.
    per_tick, interval_s : the list stream's pace (module docstring).
    """

    def __init__(self, store: ParamStore, system_id: int, component_id: int, allowed_sysids=(255,),
                 per_tick: int = 2, interval_s: float = 0.02):
        if per_tick < 1 or not interval_s >= 0.0:
            raise ValueError("per_tick must be >= 1 and interval_s >= 0")
        self.store = store
        self.system_id, self.component_id = int(system_id), int(component_id)
        self.allowed_sysids = frozenset(int(s) for s in allowed_sysids)
        self.per_tick, self.interval_s = int(per_tick), float(interval_s)
        self._queue: list[int] = []  # indices still to stream
        self._next_s = -math.inf
        self._text_id = 0x8000 + 0x3FFF  # STATUSTEXT ids 0x8000..: the next one is 0x8000

    # ------------------------------------------------------------------ messages out

    def value_message(self, name: str):
        """PARAM_VALUE of ``name`` (its accepted value)."""
        t = self.store.table
        d = t[name]
        return mavlink2.MAVLink_param_value_message(name.encode("ascii"), float(self.store.get(name)), d.param_type,
                                                    len(t), t.index[name])

    def _text(self, severity: int, text: str) -> list:
        """STATUSTEXT chunks (a long reason whole; text ids 0x8000.. so as not to mix with the loop's)."""
        self._text_id = 0x8000 + (self._text_id - 0x8000 + 1) % 0x4000
        return statustext_chunks(severity, text, self._text_id)

    # ------------------------------------------------------------------ messages in

    def for_us(self, msg) -> bool:
        ts, tc = int(getattr(msg, "target_system", -1)), int(getattr(msg, "target_component", -1))
        return ts in (0, self.system_id) and tc in (0, self.component_id)

    def handle(self, msg, now_s: float, context: SetContext) -> Reply:
        """One received message (any kind: the others give an empty reply)."""
        out = Reply()
        kind = msg.get_type()
        if kind not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET") or not self.for_us(msg):
            return out
        table = self.store.table
        if kind == "PARAM_REQUEST_LIST":
            self._queue = list(range(len(table)))
            self._next_s = -math.inf
            return out
        if kind == "PARAM_REQUEST_READ":
            idx = int(msg.param_index)
            if idx >= 0:
                if idx >= len(table):
                    out.messages.extend(self._text(mavlink2.MAV_SEVERITY_WARNING, f"param index {idx} unknown"))
                    return out
                name = table.defs[idx].name
            else:
                name = self._lookup(param_name(msg.param_id))
                if name is None:
                    out.messages.extend(self._text(mavlink2.MAV_SEVERITY_WARNING,
                                                   f"param {param_name(msg.param_id)[:16]} unknown"))
                    return out
            out.messages.append(self.value_message(name))
            return out
        # PARAM_SET
        asked = param_name(msg.param_id)
        name = self._lookup(asked)
        value = float(msg.param_value)
        src = int(msg.get_srcSystem())
        if name is None:
            res = SetResult(False, math.nan, f"{asked}: unknown parameter")
            out.messages.extend(self._text(mavlink2.MAV_SEVERITY_WARNING, f"{asked[:16]} unknown"))
            out.sets.append((src, asked, value, res))
            return out
        if src not in self.allowed_sysids:
            res = SetResult(False, self.store.get(name), f"{name}: system {src} may not set parameters")
        else:
            res = self.store.set(name, value, context)
        out.sets.append((src, name, value, res))
        out.messages.append(self.value_message(name))
        if not res.accepted:
            out.messages.extend(self._text(mavlink2.MAV_SEVERITY_WARNING, res.reason if res.reason.startswith(name) else f"{name}: {res.reason}"))
        return out

    def _lookup(self, name: str) -> str | None:
        t = self.store.table
        if name in t:
            return name
        up = name.upper()
        return up if up in t else None

    def tick(self, now_s: float) -> list:
        """The next streamed PARAM_VALUEs of a list request (at most ``per_tick`` every ``interval_s``)."""
        if not self._queue or now_s < self._next_s:
            return []
        self._next_s = now_s + self.interval_s
        batch, self._queue = self._queue[:self.per_tick], self._queue[self.per_tick:]
        return [self.value_message(self.store.table.defs[i].name) for i in batch]

    @property
    def streaming(self) -> bool:
        return bool(self._queue)

    def announce(self, records) -> list:
        """PARAM_VALUE for each record whose value was put back at apply time (``refused``), so every GCS sees
        the value in use."""
        return [self.value_message(r.name) for r in records if r.event == "refused"]
