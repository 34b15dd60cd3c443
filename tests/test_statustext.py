"""STATUSTEXT chunking (auv/wire/mavlink.py: statustext_chunks): what a ground station puts back together.

Oracles, independent of the code under test: MAVProxy 1.8.75's own reassembly (``LinkModule.master_msg_handling``,
its ``PendingText``, and the console line it prints), run on the messages as they arrive from the wire; a
reassembler written here from common.xml's wording (``id`` ≠ 0 groups, ``chunk_seq`` from 0, a NUL in the text
ends it); QGroundControl's rule from its source (``StatusTextHandler::_handleStatusText``: a chunk shorter than 50
characters ends the text, an empty one is shown as " ... "); the expected texts written out by hand.
"""
import random
import types

import pytest
from MAVProxy.modules import mavproxy_link

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2 as M


def _wire(msgs, sysid=1, compid=191):
    """Packed by our component and parsed back, as a ground station receives them."""
    mav = codec.new_codec(sysid, compid)
    p = codec.Parser()
    return [m for b in msgs for m in p.feed(codec.pack(mav, b))]


class _MAVProxyLink:
    """Just enough of a MAVProxy LinkModule to run its own STATUSTEXT handling: the real ``master_msg_handling``,
    ``emit_accumulated_statustext`` and ``colors_for_severity``; the console collects what MAVProxy prints."""

    master_msg_handling = mavproxy_link.LinkModule.master_msg_handling
    emit_accumulated_statustext = mavproxy_link.LinkModule.emit_accumulated_statustext
    colors_for_severity = mavproxy_link.LinkModule.colors_for_severity
    heartbeat_is_from_autopilot = mavproxy_link.LinkModule.heartbeat_is_from_autopilot

    def __init__(self):
        self.lines = []
        self.settings = types.SimpleNamespace(target_system=1, target_component=1)
        self.status = types.SimpleNamespace(statustexts_by_sysidcompid={}, last_apm_msg=None, last_apm_msg_time=0)
        console = types.SimpleNamespace(writeln=lambda text, **kw: self.lines.append(text))
        self.mpstate = types.SimpleNamespace(console=console)
        self.master = types.SimpleNamespace(target_system=1, target_component=1)

    def message_is_from_primary_vehicle(self, m):
        return True

    def check_watched_message(self, m, direction):
        pass

    def feed(self, msgs):
        for m in msgs:
            self.master_msg_handling(m, self.master)
        return [line.removeprefix("AP: ") for line in self.lines]


def _spec_reassemble(msgs):
    """common.xml: group by id; join in chunk_seq order; the chunk whose text field holds a NUL is the last. The
    text is ASCII, so a NUL in the 50-byte field is a decoded text shorter than 50."""
    texts, pending = [], {}
    for m in msgs:
        if m.id == 0:
            texts.append(m.text)
            continue
        chunks = pending.setdefault(m.id, {})
        chunks[m.chunk_seq] = m.text
        if len(m.text) < codec.STATUSTEXT_LEN:
            assert sorted(chunks) == list(range(m.chunk_seq + 1)), "a chunk is missing"
            texts.append("".join(chunks[i] for i in range(m.chunk_seq + 1)))
            del pending[m.id]
    assert not pending, "a text never ended"
    return texts


def _expected(text):
    """What the receiver should show, by hand: the text if it fits in 249 bytes (plus the one trailing space of a
    text of exactly 100, 150 or 200), else its first 246 bytes and "..." (ASCII texts here)."""
    if len(text) > 249:
        return text[:246] + "..."
    return text + " " if len(text) in (100, 150, 200) else text


LENGTHS = [1, 49, 50, 51, 99, 100, 101, 149, 150, 151, 199, 200, 201, 248, 249, 250, 251, 400]


def _texts(seed=14):
    rng = random.Random(seed)  # seeded: printable ASCII of each length, distinct (MAVProxy drops a repeat)
    return [f"{n:03d}:" + "".join(rng.choice("abcdefghij KLMNOP0123456789.,:()=<>") for _ in range(n - 4))
            if n >= 4 else "x" * n for n in LENGTHS]


def test_mavproxy_and_the_spec_put_every_length_back_together():
    texts = _texts()
    msgs = _wire([m for i, t in enumerate(texts) for m in codec.statustext_chunks(M.MAV_SEVERITY_WARNING, t, i + 1)])
    want = [_expected(t) for t in texts]
    assert _MAVProxyLink().feed(msgs) == want
    assert _spec_reassemble(msgs) == want


@pytest.mark.parametrize("n", LENGTHS)
def test_chunk_layout_what_qgroundcontrol_needs(n):
    (text,) = [t for t in _texts() if len(t) == n]
    msgs = _wire(codec.statustext_chunks(M.MAV_SEVERITY_INFO, text, 300))
    if n <= 50:  # one message, id 0, emitted at once by every receiver
        assert [(m.id, m.chunk_seq, m.text) for m in msgs] == [(0, 0, text)]
        return
    assert 2 <= len(msgs) <= codec.STATUSTEXT_MAX_CHUNKS == 5
    assert [m.chunk_seq for m in msgs] == list(range(len(msgs))) and {m.id for m in msgs} == {300}
    # QGroundControl ends a text at the first chunk shorter than 50 characters and shows an empty one as " ... ":
    # every chunk but the last is exactly 50, the last 1..49.
    assert all(len(m.text) == 50 for m in msgs[:-1]) and 1 <= len(msgs[-1].text) <= 49
    assert all(m.severity == M.MAV_SEVERITY_INFO for m in msgs)


def test_two_texts_in_flight_interleaved_stay_apart():
    a, b = "A" * 120, "B" * 75
    ca, cb = codec.statustext_chunks(4, a, 1), codec.statustext_chunks(4, b, 2)
    msgs = _wire([ca[0], cb[0], ca[1], cb[1], ca[2]])
    assert sorted(_MAVProxyLink().feed(msgs)) == [a, b]
    assert sorted(_spec_reassemble(msgs)) == [a, b]


def test_non_ascii_is_folded_so_no_character_is_split_and_the_chunks_stay_full():
    # Our refusal reasons carry λ, ≥, ‖, −, V̂ (V + U+0302): folded by hand per the table and NFKD
    text = ("NNB_LAM1 = 0.05 refused: λ1 ≥ 0.1 kg/s; ‖η1 − η_d‖ floor M ρ1/λ1 grows; V̂ᵀV̂ ≤ V_m; "
            "x² × 1e4 … 5 m at 47.4° N, Zürich, 日本")
    want = ("NNB_LAM1 = 0.05 refused: lambda1 >= 0.1 kg/s; ||eta1 - eta_d|| floor M rho1/lambda1 grows; VTV <= V_m; "
            "x2 x 1e4 ... 5 m at 47.4 deg N, Zurich, ??")
    assert codec.statustext_ascii(text) == want
    msgs = _wire(codec.statustext_chunks(M.MAV_SEVERITY_WARNING, text, 9))
    assert len(want) == 145 and len(msgs) == 3
    assert _MAVProxyLink().feed(msgs) == [want] == _spec_reassemble(msgs)
    assert all(len(m.text) == 50 for m in msgs[:-1])  # ASCII: 50 bytes are 50 characters for QGroundControl


def test_statustext_stays_one_message_cut_at_50():
    short = "Mission: 4 items accepted"
    (chunk,) = codec.statustext_chunks(6, short, 5)
    one = codec.statustext(6, short)
    assert (one.id, one.chunk_seq, one.text) == (chunk.id, chunk.chunk_seq, chunk.text) == (0, 0, short)
    (m,) = _wire([codec.statustext(6, "0123456789" * 8)])
    assert (m.id, m.text) == (0, "0123456789" * 5)


@pytest.mark.parametrize("bad", [0, -1, 65536])
def test_a_chunked_text_needs_an_id(bad):
    with pytest.raises(ValueError, match="1..65535"):
        codec.statustext_chunks(6, "y" * 51, bad)
    assert len(codec.statustext_chunks(6, "y" * 50, bad)) == 1  # a single message needs none


def test_random_unicode_never_more_than_five_full_chunks():
    rng = random.Random(1414)
    alphabet = "abc XYZ 019 λρη≥≤−×°…‖→ü日é\u0302"
    for _ in range(200):
        text = "".join(rng.choice(alphabet) for _ in range(rng.randrange(0, 600)))
        msgs = codec.statustext_chunks(6, text, 77)
        raw = [m._text_raw for m in msgs]
        assert len(msgs) <= 5 and all(r.isascii() for r in raw)
        assert all(len(r) == 50 for r in raw[:-1]) and len(raw[-1]) < 50 or len(msgs) == 1
        joined = b"".join(raw).decode("ascii")
        folded = codec.statustext_ascii(text)
        assert joined == (folded if len(folded) <= 50 else _expected(folded))
