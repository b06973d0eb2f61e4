"""The one image reader: size checked from the file's header before anything is decoded.

A 389 KB PNG can claim 20000 x 20000 pixels and take gigabytes to decode (a decompression bomb), and
an image of a few pixels crashes the AprilTag library. :func:`read_image` reads the dimensions from
the header (Pillow opens a file lazily, without decoding it), refuses images over ``max_pixels``
and under :data:`MIN_SIDE_PX` a side with the reason, and only then decodes with OpenCV. Nothing
raises: the caller gets ``(None, reason)`` and can report and skip the file.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = ["read_image", "image_size", "to_8bit", "MAX_PIXELS", "MIN_SIDE_PX", "IMAGE_SUFFIXES"]

# the file suffixes taken as images when a folder is listed (lower case)
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")

MAX_PIXELS = 100_000_000
"""Default limit, pixels per image (100 MP: a 12 MP survey photo is well within it)."""

MIN_SIDE_PX = 16
"""Images with a shorter side hold no marker (a tag needs its cells and its quiet zone)."""


_PIL_LOCK = threading.Lock()


def image_size(data: bytes | NDArray[np.uint8]) -> tuple[int, int] | None:
    """``(width, height)`` from an encoded image's header, without decoding it (None if unknown).

    Pillow's own decompression-bomb check (which refuses to even open an image over twice its
    limit) is off while the header is read: the caller applies its own limit to the size.
    """
    import io

    from PIL import Image

    with _PIL_LOCK:
        limit = Image.MAX_IMAGE_PIXELS
        Image.MAX_IMAGE_PIXELS = None
        try:
            with Image.open(io.BytesIO(bytes(data))) as im:
                return int(im.size[0]), int(im.size[1])
        except Exception:  # not a format Pillow knows: OpenCV may still read it
            return None
        finally:
            Image.MAX_IMAGE_PIXELS = limit


def to_8bit(image: NDArray) -> NDArray[np.uint8]:
    """16-bit grey levels to 8 bits, by the bits the data use (not by the type's 16).

    Machine-vision cameras store 10-bit or 12-bit samples in 16-bit PNGs and ``mono16`` messages;
    dividing by 256 would leave a 12-bit image at grey levels 0-15, where no marker is found. The
    shift is ``max(0, bits - 8)`` with ``bits`` the bit length of the image's largest value, so a
    full 16-bit image is divided by 256 as usual and a 12-bit one by 16.

    Parameters
    ----------
    image : ndarray (H, W) or (H, W, C), unsigned integers

    Returns
    -------
    ndarray, same shape, uint8
    """
    if image.dtype == np.uint8:
        return image
    peak = int(image.max()) if image.size else 0
    shift = max(0, peak.bit_length() - 8)
    return (image >> shift).astype(np.uint8)


def read_image(path, *, color: bool = False,
               max_pixels: int = MAX_PIXELS) -> tuple[NDArray[np.uint8] | None, str]:
    """Read an image, 8-bit grey (or BGR with ``color``), checking its size before decoding.

    16-bit images are brought to 8 bits by :func:`to_8bit` (12-bit data in a 16-bit PNG stay visible).

    Parameters
    ----------
    path : path-like or ShippedFile
        A :class:`~indoorpose._io.shipped.ShippedFile` is decoded from its bytes (errors name its path).
    color : bool
        BGR instead of grey.
    max_pixels : int
        Images with more pixels are refused unread.

    Returns
    -------
    image : ndarray (H, W) or (H, W, 3), uint8, or None
    error : str
        Empty on success, otherwise why the file was not read (it names the file).
    """
    import cv2

    from indoorpose._io.shipped import ShippedFile

    if isinstance(path, ShippedFile):  # sent by --ship-inputs: the bytes, under the sender's path
        p = path.name
        if path.data is None:
            return None, path.error
        data = np.frombuffer(path.data, dtype=np.uint8)
    else:
        p = Path(path)
        if not p.exists():
            return None, f"{p}: no such file"
        if p.is_dir():
            return None, f"{p}: is a folder"
        try:
            data = np.fromfile(str(p), dtype=np.uint8)
        except OSError as exc:
            return None, f"{p}: cannot read ({exc.strerror or exc})"
    if not data.size:
        return None, f"{p}: empty file"
    size = image_size(data)
    if size is not None:
        w, h = size
        if w * h > max_pixels:
            return None, (f"{p}: {w}x{h} pixels is over the limit of {max_pixels} per image "
                          "(--max-pixels raises it)")
        if min(w, h) < MIN_SIDE_PX:
            return None, f"{p}: {w}x{h} pixels is too small to hold a marker (at least {MIN_SIDE_PX} px a side)"
    img = cv2.imdecode(data, cv2.IMREAD_ANYDEPTH | (cv2.IMREAD_COLOR if color else cv2.IMREAD_GRAYSCALE))
    if img is None:
        return None, f"{p}: not a readable image (corrupt or unsupported format)"
    if img.dtype != np.uint8:
        if img.dtype.kind != "u":  # 32-bit float TIFF/EXR: not camera data this reader knows how to scale
            return None, f"{p}: {img.dtype} pixels are not supported (8-bit or 16-bit images)"
        img = to_8bit(img)
    h, w = img.shape[:2]
    if size is None and (w * h > max_pixels or min(w, h) < MIN_SIDE_PX):  # a format Pillow does not know
        return None, f"{p}: {w}x{h} pixels is outside the accepted sizes ({MIN_SIDE_PX} px a side to {max_pixels} pixels)"
    return img, ""
