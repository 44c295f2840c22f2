"""The records of an MCAP file, read sequentially in constant memory: what ``LogReader`` needs
(schemas, channels, metadata, messages, the footer), with the checks of ``mcap``'s
``StreamReader(validate_crcs=True)`` (magic, each chunk's CRC, the data section's CRC).

Written for speed: a chunk is decompressed into one buffer and its records are cut out of it with
``struct.unpack_from`` (the ``mcap`` package builds a record object and a stream read per field,
about 20 us per message of a race log; this is about 1 us). Record layout: the MCAP
specification, https://mcap.dev/spec.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from typing import BinaryIO

MAGIC = b"\x89MCAP0\r\n"
SCHEMA, CHANNEL, MESSAGE, CHUNK, METADATA, DATA_END, FOOTER = 0x03, 0x04, 0x05, 0x06, 0x0C, 0x0F, 0x02
RECORD_LIMIT = 4 * 2**30  # as mcap's StreamReader: a larger length is damage, not a record

_HEAD = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_CHUNK = struct.Struct("<QQQI")


class McapDamage(ValueError):
    """The file ends early or holds something that is not MCAP."""


def _string(buf, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise McapDamage("string runs past its record")
    return bytes(buf[pos + 4:end]).decode(), end


def _string_map(buf, pos: int) -> dict:
    (n,) = _U32.unpack_from(buf, pos)
    pos, end, out = pos + 4, pos + 4 + n, {}
    while pos < end:
        k, pos = _string(buf, pos)
        v, pos = _string(buf, pos)
        out[k] = v
    return out


def _schema(buf, pos: int) -> tuple:
    (sid,) = _U16.unpack_from(buf, pos)
    name, pos = _string(buf, pos + 2)
    encoding, pos = _string(buf, pos)
    (n,) = _U32.unpack_from(buf, pos)
    return SCHEMA, (sid, name, encoding, bytes(buf[pos + 4:pos + 4 + n]))


def _channel(buf, pos: int) -> tuple:
    cid, sid = struct.unpack_from("<HH", buf, pos)
    topic, pos = _string(buf, pos + 4)
    encoding, _ = _string(buf, pos)
    return CHANNEL, (cid, sid, topic, encoding)


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise McapDamage(f"unsupported chunk compression {compression!r}")


def _chunk_records(body: bytes) -> Iterator[tuple]:
    _start, _end, size, crc = _CHUNK.unpack_from(body, 0)
    compression, pos = _string(body, _CHUNK.size)
    (n,) = _U64.unpack_from(body, pos)
    pos += 8
    if pos + n > len(body):
        raise McapDamage("chunk records run past the chunk")
    data = _decompress(compression, body[pos:pos + n], size)
    if crc != 0 and zlib.crc32(data) != crc:
        raise McapDamage(f"chunk CRC mismatch (expected {crc}, calculated {zlib.crc32(data)})")
    view = memoryview(data)
    pos, total = 0, len(data)
    head, msg, msg_size = _HEAD.unpack_from, _MSG.unpack_from, _MSG.size
    while pos < total:
        if pos + 9 > total:
            raise McapDamage("a record inside a chunk is cut off")
        op, length = head(data, pos)
        pos += 9
        end = pos + length
        if end > total:
            raise McapDamage("a record inside a chunk runs past it")
        if op == MESSAGE:
            ch, _seq, log_time, publish_time = msg(data, pos)
            yield MESSAGE, (ch, log_time, publish_time, data[pos + msg_size:end])
        elif op == SCHEMA:
            yield _schema(view, pos)
        elif op == CHANNEL:
            yield _channel(view, pos)
        pos = end
    view.release()


def records(fh: BinaryIO) -> Iterator[tuple]:
    """``(opcode, fields)`` of each schema ``(id, name, encoding, data)``, channel ``(id,
    schema_id, topic, message_encoding)``, metadata ``(name, {key: value})`` and message
    ``(channel_id, log_time, publish_time, data)``, in file order (a chunk's records in place of
    the chunk), then ``(FOOTER, ())``. Raises ``McapDamage`` where the file is damaged or ends
    before its footer (what was yielded until then stands)."""
    if fh.read(8) != MAGIC:
        raise McapDamage("no MCAP magic at the start")
    crc = zlib.crc32(MAGIC)
    while True:
        head = fh.read(9)
        if len(head) < 9:
            raise McapDamage("the file ends before its footer")
        op, length = _HEAD.unpack(head)
        if length > RECORD_LIMIT:
            raise McapDamage(f"record length {length} exceeds {RECORD_LIMIT}")
        body = fh.read(length)
        if len(body) < length:
            raise McapDamage("the last record is cut off")
        if op == DATA_END:
            (expected,) = _U32.unpack_from(body, 0)
            if expected != 0 and expected != crc:
                raise McapDamage(f"data section CRC mismatch (expected {expected}, calculated {crc})")
        else:
            crc = zlib.crc32(body, zlib.crc32(head, crc))
        try:
            if op == CHUNK:
                yield from _chunk_records(body)
            elif op == MESSAGE:
                ch, _seq, log_time, publish_time = _MSG.unpack_from(body, 0)
                yield MESSAGE, (ch, log_time, publish_time, body[_MSG.size:])
            elif op == SCHEMA:
                yield _schema(body, 0)
            elif op == CHANNEL:
                yield _channel(body, 0)
            elif op == METADATA:
                name, pos = _string(body, 0)
                yield METADATA, (name, _string_map(body, pos))
            elif op == FOOTER:
                yield FOOTER, ()
                return
        except struct.error as exc:
            raise McapDamage(f"a record is shorter than its fields ({exc})") from None
        except UnicodeDecodeError as exc:
            raise McapDamage(f"a name is not UTF-8 ({exc})") from None
