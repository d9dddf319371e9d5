"""The compressed JSON column type: ``j`` + UTF-8 JSON, or ``z`` + zlib-compressed JSON when large.

The one-byte tag lets the reader tell the two apart, so the threshold (``MRS_COMPRESS_MIN_BYTES``)
can change freely and every database written so far stays readable. JSON is written and read with orjson,
several times faster than the json module on the large float arrays of problems and results, and the zlib
streams with ISA-L (``isal``): the same format as zlib's, made faster (README, Performance, has the times).
"""

from __future__ import annotations

from typing import Any

import orjson
from isal import isal_zlib
from sqlalchemy import Dialect, LargeBinary
from sqlalchemy.types import TypeDecorator

PLAIN = b"j"
COMPRESSED = b"z"
DEFAULT_MIN_COMPRESS = 4096
#: ISA-L's default level: a stream any zlib reads (HTTP's ``deflate`` coding), faster than zlib's own fastest
#: level and a little smaller; the API compresses every problem it queues, a worker every result.
LEVEL = 2
#: As the json module: numpy values and non-string keys (as strings) serialize.
_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS


class JSONText(bytes):
    """A value already serialized as compact JSON (:meth:`of`), stored as it is: a caller that needs the text
    anyway (e.g. for its size) does not serialize the value twice."""

    @classmethod
    def of(cls, value: Any) -> "JSONText":
        """``value`` as compact JSON (NaN and infinities become null: the request checks refuse them in a problem,
        and a result's are None already)."""
        return cls(orjson.dumps(value, option=_OPTIONS))


def encode(value: Any, min_compress: int = DEFAULT_MIN_COMPRESS) -> bytes:
    """Tagged bytes of ``value`` (or of a :class:`JSONText` as it is) as compact JSON."""
    return encode_sized(value, min_compress)[0]


def encode_sized(value: Any, min_compress: int = DEFAULT_MIN_COMPRESS) -> tuple[bytes, int]:
    """The tagged bytes of ``value`` and the length of its JSON text (what a quota counts), serialized once."""
    raw = value if isinstance(value, JSONText) else JSONText.of(value)
    if len(raw) >= min_compress:
        return COMPRESSED + isal_zlib.compress(raw, LEVEL), len(raw)
    return PLAIN + raw, len(raw)


def json_text(blob: bytes) -> bytes:
    """The JSON text of a stored blob, not parsed (the API sends it as it is)."""
    blob = bytes(blob)
    tag, body = blob[:1], blob[1:]
    if tag == COMPRESSED:
        return isal_zlib.decompress(body)
    if tag == PLAIN:
        return body
    raise ValueError(f"unknown blob tag {tag!r}")


def deflated(blob: bytes) -> bytes | None:
    """The zlib stream of a compressed blob, which is HTTP's ``deflate`` content coding, or None for a plain one."""
    blob = bytes(blob)
    return blob[1:] if blob[:1] == COMPRESSED else None


class CompressedJSON(TypeDecorator):
    """A JSON value in a binary column, compressed from ``min_compress`` bytes on.

    ``CompressedJSON(parse=False)`` reads the JSON text as bytes instead of parsing it (for
    ``type_coerce`` in a query that only passes the text on).
    """

    impl = LargeBinary
    cache_ok = True

    def __init__(self, min_compress: int = DEFAULT_MIN_COMPRESS, parse: bool = True) -> None:
        super().__init__()
        self.min_compress = min_compress
        self.parse = parse

    def process_bind_param(self, value: Any, dialect: Dialect) -> bytes | None:
        return None if value is None else encode(value, self.min_compress)

    def process_result_value(self, value: bytes | None, dialect: Dialect) -> Any:
        if value is None:
            return None
        text = json_text(value)
        return orjson.loads(text) if self.parse else text
