"""JSON blobs for the store: ``j`` + UTF-8 JSON, or ``z`` + zlib-compressed JSON when large.

The one-byte prefix lets the reader tell the two apart, so the threshold can change freely.
"""

from __future__ import annotations

import json
import zlib
from typing import Any

PLAIN = b"j"
COMPRESSED = b"z"
DEFAULT_MIN_COMPRESS = 4096


def dumps(value: Any) -> bytes:
    """Compact JSON bytes; NaN and infinities are refused (JSON has none)."""
    return json.dumps(value, separators=(",", ":"), allow_nan=False).encode()


def encode(value: Any, min_compress: int = DEFAULT_MIN_COMPRESS) -> bytes:
    raw = dumps(value)
    if len(raw) >= min_compress:
        return COMPRESSED + zlib.compress(raw, 6)
    return PLAIN + raw


def decode_bytes(blob: bytes) -> bytes:
    """The JSON text of a stored blob (no parsing: the API can send it as is)."""
    blob = bytes(blob)
    tag, body = blob[:1], blob[1:]
    if tag == COMPRESSED:
        return zlib.decompress(body)
    if tag == PLAIN:
        return body
    raise ValueError(f"unknown blob tag {tag!r}")


def decode(blob: bytes | None) -> Any:
    return None if blob is None else json.loads(decode_bytes(blob))
