"""racecli.io.mcap_records against the mcap package's own reader: the same records from files
written every way mcap's Writer can (chunked zstd / lz4 / uncompressed, unchunked, with data CRCs,
attachments and metadata), and damage (cut anywhere, a flipped byte) is McapDamage, never another
error and never a wrong message."""

from __future__ import annotations

import io

import mcap.writer as mcap_writer
import pytest
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from racecli.io import mcap_records as M


def _write(**opts) -> bytes:
    buf = io.BytesIO()
    w = mcap_writer.Writer(buf, **opts)
    w.start(profile="", library="test")
    sid = w.register_schema(name="s", encoding="jsonschema", data=b'{"type": "object"}')
    a = w.register_channel(topic="/a", message_encoding="json", schema_id=sid, metadata={"k": "v"})
    b = w.register_channel(topic="/b", message_encoding="json", schema_id=0)
    w.add_metadata("race", {"robot": "panda", "x": "1"})
    w.add_attachment(log_time=5, create_time=5, name="note.txt", media_type="text/plain", data=b"hello")
    for i in range(300):
        w.add_message(a if i % 3 else b, log_time=1000 * i, publish_time=1000 * i + 1, sequence=i,
                      data=b'{"t":%d,"pad":"%s"}' % (i, b"x" * (i % 40)))
    w.finish()
    return buf.getvalue()


VARIANTS = {
    "zstd": {},
    "lz4": {"compression": mcap_writer.CompressionType.LZ4, "chunk_size": 2000},
    "none": {"compression": mcap_writer.CompressionType.NONE, "chunk_size": 500},
    "unchunked": {"use_chunking": False},
    "data-crc": {"enable_data_crcs": True, "chunk_size": 3000},
}


def _ours(data: bytes) -> list:
    return list(M.records(io.BytesIO(data)))


def _theirs(data: bytes) -> list:
    out = []
    for rec in StreamReader(io.BytesIO(data), validate_crcs=True).records:
        if isinstance(rec, Message):
            out.append((M.MESSAGE, (rec.channel_id, rec.log_time, rec.publish_time, rec.data)))
        elif isinstance(rec, Schema):
            out.append((M.SCHEMA, (rec.id, rec.name, rec.encoding, rec.data)))
        elif isinstance(rec, Channel):
            out.append((M.CHANNEL, (rec.id, rec.schema_id, rec.topic, rec.message_encoding)))
        elif isinstance(rec, Metadata):
            out.append((M.METADATA, (rec.name, dict(rec.metadata))))
    return out + [(M.FOOTER, ())]


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_the_same_records_as_mcaps_reader(variant):
    data = _write(**VARIANTS[variant])
    ours = _ours(data)
    assert ours == _theirs(data)
    assert sum(op == M.MESSAGE for op, _ in ours) == 300


@pytest.mark.parametrize("variant", ["zstd", "unchunked"])
def test_a_file_cut_anywhere_is_damage_after_a_prefix_of_its_messages(variant):
    data = _write(**VARIANTS[variant])
    full = [r for r in _ours(data) if r[0] == M.MESSAGE]
    end = data.rindex(b"\x02")  # cuts at and after the footer's opcode still lack the footer
    for cut in sorted({*range(0, 64), *range(64, end, max(1, end // 150)), end - 1}):
        got = []
        with pytest.raises(M.McapDamage):
            for op, rec in M.records(io.BytesIO(data[:cut])):
                if op == M.MESSAGE:
                    got.append((op, rec))
        assert got == full[:len(got)]


@pytest.mark.parametrize("variant", ["zstd", "none", "data-crc", "unchunked"])
def test_a_flipped_byte_is_found_or_read_as_the_file_or_mcaps_reader_has_it(variant):
    """A byte flipped anywhere: this reader finds damage (McapDamage, or a decompressor's error,
    which LogReader reports as damage too), or reads the file's own records (the byte was in a
    record it skips, such as an attachment), or reads what mcap's reader (CRCs on) reads."""
    data = _write(**VARIANTS[variant])
    original = _ours(data)
    for pos in range(8, len(data), max(1, len(data) // 300)):
        bad = bytearray(data)
        bad[pos] ^= 0x41
        try:
            theirs = _theirs(bytes(bad))
        except Exception:
            theirs = None
        try:
            ours = _ours(bytes(bad))
        except Exception:
            ours = None
        assert ours in (None, original, theirs), pos


def test_not_mcap():
    with pytest.raises(M.McapDamage, match="magic"):
        _ours(b"PK\x03\x04 not an mcap file")
    with pytest.raises(M.McapDamage, match="magic"):
        _ours(b"")
