"""The one image reader: size checked from the file's header before anything is decoded.

A 389 KB PNG can claim 20000 x 20000 pixels and take gigabytes to decode (a decompression bomb), and
an image of a few pixels crashes the AprilTag library. :func:`read_image` reads the dimensions from
the header (Pillow opens a file lazily, without decoding it), refuses images over ``max_pixels``
and under :data:`MIN_SIDE_PX` a side with the reason, and only then decodes with OpenCV. Nothing
raises: the caller gets ``(None, reason)`` and can report and skip the file.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from indoorpose._io.errors import FileFormatError
from indoorpose._io.inputs import IMAGE_SUFFIXES, list_folder, read_input_bytes

__all__ = ["read_image", "image_size", "ImageOrientationWarning", "to_8bit", "list_images", "MAX_PIXELS", "MIN_SIDE_PX",
           "IMAGE_SUFFIXES",
           "MAX_IMAGE_BYTES"]

MAX_PIXELS = 100_000_000
"""Default limit, pixels per image (100 MP: a 12 MP survey photo is well within it)."""

MAX_IMAGE_BYTES = 2 * 1024**3
"""Largest image file read, bytes (a 100 MP 16-bit TIFF is 200 MB)."""


def list_images(folder: str | os.PathLike) -> list[str]:
    """The image files of ``folder`` (by :data:`IMAGE_SUFFIXES`) in natural order (``2.png`` before ``10.png``);
    the folder is noted as an input, so no output of the command lands on its images."""
    return list_folder(folder, IMAGE_SUFFIXES)


MIN_SIDE_PX = 16
"""Images with a shorter side hold no marker (a tag needs its cells and its quiet zone)."""


_PIL_LOCK = threading.Lock()


def image_size(data: bytes | NDArray[np.uint8]) -> tuple[int, int] | None:
    """``(width, height)`` from an encoded image's header, without decoding it (None if unknown).

    Pillow's own decompression-bomb check (which refuses to even open an image over twice its
    limit) is off while the header is read: the caller applies its own limit to the size.
    """
    head = _header(data)
    return None if head is None else head[0]


#: a PNG file's first 8 bytes, then its IHDR chunk's length (13) and type
_PNG_START = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR"


def _header(data: bytes | NDArray[np.uint8]) -> tuple[tuple[int, int], int] | None:
    """``((width, height), EXIF orientation)`` of the stored pixels (orientation 1 when there is none).

    A PNG's size is read from its IHDR chunk here (what Pillow reads; its orientation is never used, see below):
    loading Pillow costs a one-photo command 20-25 ms. Every other format goes through Pillow."""
    head = bytes(data[:24])
    if head[:16] == _PNG_START and len(head) == 24:
        # IHDR: width and height, 4-byte big-endian unsigned, right after the chunk type
        return (int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")), 1
    import io

    from PIL import Image

    with _PIL_LOCK:
        limit = Image.MAX_IMAGE_PIXELS
        Image.MAX_IMAGE_PIXELS = None
        try:
            with Image.open(io.BytesIO(bytes(data))) as im:
                orientation = 1
                if im.format in ("JPEG", "MPO", "TIFF", "WEBP"):  # a PNG's EXIF may follow its pixels: never decode
                    try:
                        orientation = int(im.getexif().get(0x0112, 1) or 1)
                    except Exception:  # a broken EXIF block: the pixels are still the pixels
                        orientation = 1
                return (int(im.size[0]), int(im.size[1])), orientation
        except Exception:  # not a format Pillow knows: OpenCV may still read it
            return None
        finally:
            Image.MAX_IMAGE_PIXELS = limit


class ImageOrientationWarning(UserWarning):
    """An image carries an EXIF orientation other than 1, which is not applied (see :func:`read_image`)."""


_EXIF_TURNS = {2: "mirrored", 3: "rotated 180 deg", 4: "mirrored vertically", 5: "transposed",
               6: "rotated 90 deg clockwise", 7: "transversed", 8: "rotated 90 deg counter-clockwise"}
_ORIENTATIONS_SAID: set[int] = set()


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

    16-bit images are brought to 8 bits by :func:`to_8bit` (12-bit data in a 16-bit PNG stay visible). An EXIF
    orientation is not applied (the camera is calibrated in the sensor's pixel grid, as stored); the first image
    of each orientation other than 1 gives an :class:`ImageOrientationWarning` saying so.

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

    p: str | Path
    if isinstance(path, ShippedFile):  # sent by --ship-inputs: the bytes, under the sender's path
        p = path.name
        if path.data is None:
            return None, path.error
        data = np.frombuffer(path.data, dtype=np.uint8)
    else:
        p = Path(path)
        if not os.path.lexists(p):
            return None, f"{p}: no such file"
        if p.is_dir():
            return None, f"{p}: is a folder"
        try:
            data = np.frombuffer(read_input_bytes(p, MAX_IMAGE_BYTES, "image"), dtype=np.uint8)
        except FileFormatError as exc:
            return None, str(exc)
    if not data.size:
        return None, f"{p}: empty file"
    head = _header(data)
    size = None if head is None else head[0]
    if head is not None and head[1] != 1 and head[1] not in _ORIENTATIONS_SAID:
        import warnings

        _ORIENTATIONS_SAID.add(head[1])
        warnings.warn(f"{p}: EXIF orientation {head[1]} ({_EXIF_TURNS.get(head[1], 'unknown')} for display) is not "
                      "applied: the pixels are used as the sensor stored them, the frame the camera is calibrated "
                      f"in (the same for every other image with orientation {head[1]})",
                      ImageOrientationWarning, stacklevel=2)
    if size is not None:
        w, h = size
        if w * h > max_pixels:
            return None, (f"{p}: {w}x{h} pixels is over the limit of {max_pixels} per image "
                          "(--max-pixels raises it)")
        if min(w, h) < MIN_SIDE_PX:
            return None, f"{p}: {w}x{h} pixels is too small to hold a marker (at least {MIN_SIDE_PX} px a side)"
    # the stored pixels, not turned by their EXIF orientation: intrinsics (cx, cy, distortion) are of the sensor's
    # pixel grid, and a turned image would be located with a mirrored principal point (a wrong pose)
    decoded = cv2.imdecode(data, cv2.IMREAD_ANYDEPTH | cv2.IMREAD_IGNORE_ORIENTATION
                           | (cv2.IMREAD_COLOR if color else cv2.IMREAD_GRAYSCALE))
    if decoded is None:
        return None, f"{p}: not a readable image (corrupt or unsupported format)"
    if decoded.dtype.kind != "u":  # 32-bit float TIFF/EXR: not camera data this reader knows how to scale
        return None, f"{p}: {decoded.dtype} pixels are not supported (8-bit or 16-bit images)"
    img = np.asarray(decoded, dtype=np.uint8) if decoded.dtype == np.uint8 else to_8bit(np.asarray(decoded))
    h, w = img.shape[:2]
    if size is None and (w * h > max_pixels or min(w, h) < MIN_SIDE_PX):  # a format Pillow does not know
        return None, (f"{p}: {w}x{h} pixels is outside the accepted sizes ({MIN_SIDE_PX} px a side to {max_pixels} "
                      "pixels)")
    return img, ""
