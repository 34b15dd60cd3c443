"""The vehicle's side of the MAVLink mission protocol (https://mavlink.io/en/services/mission.html), pure.

:class:`MissionServer` takes the mission messages addressed to it (``target_system`` ours, ``target_component``
ours or 0) with the time they arrived (s, the loop's clock) and returns the replies, addressed to the sender;
:meth:`MissionServer.tick` sends the retries. No clock, no socket: the loop passes both in, so that a replay
of the recorded messages at their recorded times gives the same replies and the same mission.

Upload (MISSION_COUNT → MISSION_REQUEST_INT 0..n−1 → MISSION_ITEM_INT each → MISSION_ACK):

* Each item is checked on arrival (:func:`autopilot.mission.convert.check_item`); the first bad one ends the
  transfer with MISSION_ACK(its MAV_MISSION_RESULT) and a STATUSTEXT with the reason.
* The new mission is built aside and replaces the old one **atomically** at the final MISSION_ACK(ACCEPTED):
  a refused, cancelled or timed-out upload leaves the old mission, its legs and its version as they were.
* A request not answered within ``request_timeout_s`` (1.0 s) is sent again, at most ``retries`` (5) times;
  one more timeout ends the transfer with MISSION_ACK(MAV_MISSION_OPERATION_CANCELLED) to the partner, 6 s
  after the last item. ArduPilot (``MissionItemProtocol.cpp``) re-requests every 1 s without a count and
  cancels 8 s after the last item; PX4 (``mavlink_mission.cpp``) re-requests every 0.25 s and gives up after
  5 s. 1 s suits a lossy acoustic or tethered link better than 0.25 s and the count bounds the wait.
* A duplicate item (seq already received: the partner answered a request and its retry) is ignored; an item
  ahead of the one requested is answered by requesting the expected one again (counted as a retry); an item
  with seq ≥ count (the partner has more items than it announced) ends the transfer with
  MAV_MISSION_INVALID_SEQUENCE. A duplicate of the last item after the final ACK (the partner lost it) gets the
  ACK again, as PX4 does.
* One partner at a time: while an upload runs, another system/component's MISSION_COUNT, item or
  MISSION_CLEAR_ALL gets MAV_MISSION_DENIED, and downloads are denied (ArduPilot's rule); the partner itself
  may restart with a new MISSION_COUNT or cancel with a MISSION_ACK. While a download runs (from
  MISSION_REQUEST_LIST until the partner's MISSION_ACK, its request of the last item, or 6 s without a
  request), another partner's upload or clear is denied too, so nobody downloads half of two missions.
* count > ``capacity`` (500) → MAV_MISSION_NO_SPACE; count 0 → an empty mission at once.

Download: MISSION_REQUEST_LIST → MISSION_COUNT; MISSION_REQUEST_INT → MISSION_ITEM_INT, the legacy
MISSION_REQUEST → a float MISSION_ITEM (as ArduPilot answers); a seq out of range → MAV_MISSION_INVALID_SEQUENCE.
Uploads take MISSION_ITEM_INT and the legacy MISSION_ITEM (x/y as degrees or metres); we request with
MISSION_REQUEST_INT.

MISSION_CLEAR_ALL → MISSION_ACK(ACCEPTED), an empty mission (MAV_MISSION_TYPE_ALL also accepted: we hold no
fence or rally points). MISSION_SET_CURRENT with 0 ≤ seq < count → the event ``("set_current", seq)`` and
MISSION_CURRENT echoing exactly that seq (ArduPilot does the same because ground stations take the echo as the
acknowledgement; seq 0, home, means "from the first item"); out of range → a STATUSTEXT warning and nothing else
(ArduPilot sends nothing).

Fence and rally (MAV_MISSION_TYPE_FENCE / RALLY) → MISSION_ACK(MAV_MISSION_UNSUPPORTED) with that type.

Events (:meth:`MissionServer.pop_events`) for the guidance and the log: ``("mission_replaced", n)`` (n items,
home included), ``("cleared",)``, ``("set_current", seq)``, ``("upload_failed", seq, result, reason)``
(seq −1 when no item is at fault).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from auv.wire.mavlink import mavlink2, statustext, statustext_chunks
from autopilot.guidance.legs import Leg
from autopilot.mission.convert import MAX_RANGE_M, Home, MissionRefused, check_item, to_legs
from autopilot.mission.items import (BadItem, MissionItem, item_float_message, item_from_message,
                                     item_int_message)

__all__ = ["MissionServer", "MISSION_MESSAGES", "item_reached"]

M = mavlink2
MISSION_MESSAGES = frozenset({
    "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT",
    "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT"})
"""The message types :meth:`MissionServer.handle` consumes."""

_MISSION = M.MAV_MISSION_TYPE_MISSION
UINT16_MAX = 65535


def item_reached(seq: int):
    """MISSION_ITEM_REACHED for item ``seq`` (the guidance reached it)."""
    return M.MAVLink_mission_item_reached_message(seq)


@dataclass
class _Upload:
    partner: tuple[int, int]
    count: int
    received: list[MissionItem] = field(default_factory=list)
    last_request_s: float = 0.0
    retries_done: int = 0

    @property
    def next_seq(self) -> int:
        return len(self.received)


@dataclass
class _Download:
    partner: tuple[int, int]
    last_request_s: float


class MissionServer:
    """The mission protocol's server for one component (``system_id``, ``component_id``).

    Parameters
    ----------
    capacity : int
        Largest mission accepted (items, home included).
    request_timeout_s : float
        Time before an unanswered MISSION_REQUEST_INT is sent again, s.
    retries : int
        Re-sends of one request before the upload is cancelled.
    home : Home or None
        Reference of the global frames; without one, global items are refused (:meth:`set_home`).
    item0_is_home : bool
        ArduPilot's convention: seq 0 is home and is not flown (see :mod:`autopilot.mission.convert`).
    """

    def __init__(self, system_id: int, component_id: int, *, capacity: int = 500, request_timeout_s: float = 1.0,
                 retries: int = 5, home: Home | None = None, item0_is_home: bool = True,
                 max_range_m: float = MAX_RANGE_M):
        if not (0 < capacity <= UINT16_MAX and request_timeout_s > 0 and retries >= 0):
            raise ValueError("capacity in 1..65535, request_timeout_s > 0, retries >= 0")
        self.system_id, self.component_id = int(system_id), int(component_id)
        self.capacity, self.request_timeout_s, self.retries = int(capacity), float(request_timeout_s), int(retries)
        self.home, self.item0_is_home, self.max_range_m = home, bool(item0_is_home), float(max_range_m)
        self.items: tuple[MissionItem, ...] = ()
        self.legs: tuple[Leg, ...] = ()
        self.version = 0
        self._upload: _Upload | None = None
        self._download: _Download | None = None
        self._last_done: tuple[tuple[int, int], int] | None = None  # (partner, last seq) of the last upload
        self._events: list[tuple] = []
        self._text_id = 0xC000 + 0x3FFF  # STATUSTEXT ids 0xC000..: the next one is 0xC000

    # ------------------------------------------------------------------ state
    @property
    def uploading(self) -> bool:
        """An upload is in progress (downloads and other partners are refused)."""
        return self._upload is not None

    def set_home(self, home: Home | None) -> None:
        """The home of the global frames from now on. The legs of the stored mission are not recomputed: call
        :func:`autopilot.mission.convert.to_legs` with ``items`` and the new home where that is wanted."""
        self.home = home

    def load(self, items) -> None:
        """Make ``items`` (a mission file's, :func:`autopilot.mission.wpl.load_wpl`) the stored mission, as an
        accepted upload would (no event). Raises :class:`~autopilot.mission.convert.MissionRefused` naming every
        item that cannot be flown, and keeps the old mission then."""
        items = tuple(items)
        if len(items) > self.capacity:
            raise ValueError(f"{len(items)} items: more than this autopilot stores ({self.capacity})")
        legs = tuple(to_legs(items, self.home, item0_is_home=self.item0_is_home, max_range_m=self.max_range_m))
        self.items, self.legs = items, legs
        self.version += 1

    def pop_events(self) -> list[tuple]:
        """The events since the last call (oldest first)."""
        out, self._events = self._events, []
        return out

    def mission_current(self, seq: int, state: int | None = None, mission_mode: int = 0):
        """MISSION_CURRENT for the stored mission: ``total`` as ArduPilot counts it (home excluded under
        ``item0_is_home``; UINT16_MAX with no mission), ``state`` a MISSION_STATE (default: NO_MISSION or
        ACTIVE)."""
        n = len(self.items)
        total = UINT16_MAX if n == 0 else n - (1 if self.item0_is_home else 0)
        if state is None:
            state = M.MISSION_STATE_NO_MISSION if n == 0 else M.MISSION_STATE_ACTIVE
        return M.MAVLink_mission_current_message(seq, total, state, mission_mode)

    # ------------------------------------------------------------------ input
    def addressed_to_us(self, msg) -> bool:
        return (getattr(msg, "target_system", None) == self.system_id
                and getattr(msg, "target_component", None) in (self.component_id, 0))

    def handle(self, msg, now_s: float) -> list:
        """Replies to one received message (empty for a message that is not a mission message for us)."""
        kind = msg.get_type()
        if kind not in MISSION_MESSAGES or not self.addressed_to_us(msg):
            return []
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        self._expire_download(now_s)
        mission_type = getattr(msg, "mission_type", _MISSION)
        if kind == "MISSION_CLEAR_ALL" and mission_type == M.MAV_MISSION_TYPE_ALL:
            return self._clear(sender, mission_type)
        if kind == "MISSION_ACK":
            return self._ack_received(sender, mission_type, msg.type)
        if mission_type != _MISSION:
            return [self._ack(sender, M.MAV_MISSION_UNSUPPORTED, mission_type),
                    statustext(M.MAV_SEVERITY_WARNING, "Mission: only flight missions, no fence/rally")]
        if kind == "MISSION_COUNT":
            return self._count(sender, msg.count, now_s)
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._item(sender, msg, now_s)
        if kind == "MISSION_REQUEST_LIST":
            return self._request_list(sender, now_s)
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return self._request(sender, msg.seq, kind == "MISSION_REQUEST_INT", now_s)
        if kind == "MISSION_CLEAR_ALL":
            return self._clear(sender, mission_type)
        return self._set_current(msg.seq)  # MISSION_SET_CURRENT

    def tick(self, now_s: float) -> list:
        """Retries of the outstanding request, and the end of an upload whose partner went silent."""
        self._expire_download(now_s)
        up = self._upload
        if up is None or now_s - up.last_request_s < self.request_timeout_s:
            return []
        if up.retries_done >= self.retries:
            return self._abort(M.MAV_MISSION_OPERATION_CANCELLED, -1,
                               f"no item {up.next_seq} after {self.retries} retries")
        up.retries_done += 1
        up.last_request_s = now_s
        return [self._request_msg(up)]

    # ------------------------------------------------------------------ messages out
    def _ack(self, to: tuple[int, int], result: int, mission_type: int = _MISSION):
        return M.MAVLink_mission_ack_message(to[0], to[1], result, mission_type)

    def _request_msg(self, up: _Upload):
        return M.MAVLink_mission_request_int_message(up.partner[0], up.partner[1], up.next_seq, _MISSION)

    # ------------------------------------------------------------------ upload
    def _busy_for(self, sender: tuple[int, int]) -> bool:
        """Someone else holds the mission (an upload, or a download in progress)."""
        if self._upload is not None and self._upload.partner != sender:
            return True
        return self._download is not None and self._download.partner != sender

    def _count(self, sender, count: int, now_s: float) -> list:
        if self._busy_for(sender):
            return [self._ack(sender, M.MAV_MISSION_DENIED)]
        self._upload = None  # the partner restarts: its previous transfer is dropped
        if count > self.capacity:
            self._events.append(("upload_failed", -1, M.MAV_MISSION_NO_SPACE, f"{count} items > {self.capacity}"))
            return [self._ack(sender, M.MAV_MISSION_NO_SPACE),
                    statustext(M.MAV_SEVERITY_WARNING, f"Mission: only {self.capacity} items are supported")]
        if count == 0:
            return self._replace(sender, [])
        self._upload = _Upload(sender, count, last_request_s=now_s)
        return [self._request_msg(self._upload)]

    def _item(self, sender, msg, now_s: float) -> list:
        up = self._upload
        if up is None:
            if self._last_done == (sender, msg.seq):
                return [self._ack(sender, M.MAV_MISSION_ACCEPTED)]  # the partner lost our final ACK
            return []
        if sender != up.partner:
            return [self._ack(sender, M.MAV_MISSION_DENIED)]
        seq = msg.seq
        if seq >= up.count:
            return self._abort(M.MAV_MISSION_INVALID_SEQUENCE, seq,
                               f"item {seq} but the count was {up.count}")
        if seq < up.next_seq:
            return []  # a duplicate: already stored
        if seq > up.next_seq:
            if up.retries_done >= self.retries:
                return self._abort(M.MAV_MISSION_INVALID_SEQUENCE, seq,
                                   f"item {seq} again instead of {up.next_seq}")
            up.retries_done += 1
            up.last_request_s = now_s
            return [self._request_msg(up)]
        try:
            item = item_from_message(msg)
        except BadItem as e:
            return self._abort(e.result, seq, e.reason)
        refusal = check_item(item, self.home, item0_is_home=self.item0_is_home, max_range_m=self.max_range_m)
        if refusal is not None:
            return self._abort(refusal.result, seq, refusal.reason)
        up.received.append(item)
        up.retries_done = 0
        up.last_request_s = now_s
        if up.next_seq < up.count:
            return [self._request_msg(up)]
        return self._replace(sender, up.received)

    def _replace(self, sender, items: list[MissionItem]) -> list:
        try:
            legs = to_legs(items, self.home, item0_is_home=self.item0_is_home, max_range_m=self.max_range_m)
        except MissionRefused as e:  # every item was checked on arrival; a guard, not a path
            first = e.errors[0]
            return self._abort(first.result, first.seq, first.reason, to=sender)
        self.items, self.legs = tuple(items), tuple(legs)
        self.version += 1
        self._upload = None
        self._last_done = (sender, len(items) - 1) if items else None
        self._events.append(("mission_replaced", len(items)))
        return [self._ack(sender, M.MAV_MISSION_ACCEPTED),
                statustext(M.MAV_SEVERITY_INFO, f"Mission: {len(items)} items accepted")]

    def _abort(self, result: int, seq: int, reason: str, to: tuple[int, int] | None = None) -> list:
        """End the upload (the old mission stays): MISSION_ACK(result) to the partner and the reason."""
        up, self._upload = self._upload, None
        self._events.append(("upload_failed", seq, result, reason))
        text = f"Mission refused: {reason}" if seq < 0 else f"Mission item {seq}: {reason}"  # 50 bytes are sent
        self._text_id = 0xC000 + (self._text_id - 0xC000 + 1) % 0x4000  # not the loop's ids
        return [self._ack(to if to is not None else up.partner, result),
                *statustext_chunks(M.MAV_SEVERITY_WARNING, text, self._text_id)]

    def _ack_received(self, sender, mission_type: int, result: int) -> list:
        if self._download is not None and self._download.partner == sender:
            self._download = None
        if self._upload is not None and self._upload.partner == sender and mission_type == _MISSION:
            self._upload = None  # the partner cancelled
            self._events.append(("upload_failed", -1, result, "cancelled by the ground station"))
        return []

    # ------------------------------------------------------------------ download
    def _expire_download(self, now_s: float) -> None:
        d = self._download
        if d is not None and now_s - d.last_request_s >= self.request_timeout_s * (self.retries + 1):
            self._download = None

    def _request_list(self, sender, now_s: float) -> list:
        if self._upload is not None:
            return [self._ack(sender, M.MAV_MISSION_DENIED)]
        self._download = _Download(sender, now_s) if self.items else None
        return [M.MAVLink_mission_count_message(sender[0], sender[1], len(self.items), _MISSION)]

    def _request(self, sender, seq: int, as_int: bool, now_s: float) -> list:
        if self._upload is not None:
            return [self._ack(sender, M.MAV_MISSION_DENIED)]
        if seq >= len(self.items):
            return [self._ack(sender, M.MAV_MISSION_INVALID_SEQUENCE)]
        if self._download is not None and self._download.partner == sender:
            self._download = None if seq == len(self.items) - 1 else _Download(sender, now_s)
        item = self.items[seq]
        return [item_int_message(item, *sender) if as_int else item_float_message(item, *sender)]

    # ------------------------------------------------------------------ clear, set current
    def _clear(self, sender, mission_type: int) -> list:
        if self._busy_for(sender):
            return [self._ack(sender, M.MAV_MISSION_DENIED, mission_type)]
        if self._upload is not None:
            self._upload = None
            self._events.append(("upload_failed", -1, M.MAV_MISSION_OPERATION_CANCELLED, "cleared"))
        self.items, self.legs = (), ()
        self.version += 1
        self._last_done = None
        self._events.append(("cleared",))
        return [self._ack(sender, M.MAV_MISSION_ACCEPTED, mission_type)]

    def _set_current(self, seq: int) -> list:
        n = len(self.items)
        if not 0 <= seq < n:
            return [statustext(M.MAV_SEVERITY_WARNING, f"Mission: no item {seq} ({n} items)")]
        self._events.append(("set_current", seq))
        return [self.mission_current(seq)]
