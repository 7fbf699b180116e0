"""A simulator's frame as a data URL for the page: JPEG with Pillow where it is installed (it
comes with imageio, the ``sim`` extra), else PNG from the standard library alone. Nothing is
fetched: the page shows the URL as an image's source (its CSP allows ``data:`` images)."""

from __future__ import annotations

import base64
import io
import struct
import zlib

import numpy as np

JPEG_QUALITY = 80


def data_url(image: np.ndarray) -> str:
    """``image`` (H×W×3 uint8) as ``data:image/jpeg;base64,...`` (or ``image/png``)."""
    rgb = np.ascontiguousarray(np.asarray(image, dtype=np.uint8)[:, :, :3])
    try:
        from PIL import Image
    except ImportError:
        return "data:image/png;base64," + base64.b64encode(png(rgb)).decode("ascii")
    buffer = io.BytesIO()
    Image.fromarray(rgb).save(buffer, format="JPEG", quality=JPEG_QUALITY)
    return "data:image/jpeg;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def png(rgb: np.ndarray) -> bytes:
    """A truecolour PNG of ``rgb`` (H×W×3 uint8), filter 0 on every row."""
    h, w, _ = rgb.shape
    raw = np.concatenate([np.zeros((h, 1), np.uint8), rgb.reshape(h, w * 3)], axis=1).tobytes()

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")
