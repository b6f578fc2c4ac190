"""Image files: reading one camera frame from disk, expanding folders into image lists.

An image stored in colour is reduced to one channel with OpenCV's BGR -> grey
conversion (ITU-R BT.601 luma, Y = 0.299 R + 0.587 G + 0.114 B; the thesis'
Eq. 3.7 misprints 0.144 for 0.114). For an IR webcam the three channels carry
the same near-infrared signal, so the luma is that signal.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..camera import decode_image_file

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")


def read_gray(path) -> np.ndarray:
    """One image file as a grey uint8 array of shape (H, W) (colour by BT.601 luma, OpenCV's rule).

    Errors as for :func:`read_image`.
    """
    image = read_image(path)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image


def read_image(path) -> np.ndarray:
    """One image file as uint8, (H, W) grey or (H, W, 3) BGR (alpha dropped, 16 bit scaled)."""
    path = Path(path)
    image = decode_image_file(path)
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise ValueError(f"{path}: unsupported pixel type {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 4:
        image = image[:, :, :3]
    elif image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    return np.ascontiguousarray(image)


def expand_image_paths(items) -> list[Path]:
    """Files and folders -> a list of image files (a folder's images sorted by name).

    Raises
    ------
    ValueError
        For a path that does not exist, or a folder with no image files.
    """
    paths: list[Path] = []
    for item in items:
        item = Path(item)
        if item.is_dir():
            found = sorted(p for p in item.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            if not found:
                raise ValueError(f"{item}: folder holds no image files ({', '.join(IMAGE_SUFFIXES)})")
            paths.extend(found)
        elif item.exists():
            paths.append(item)
        else:
            raise ValueError(f"{item}: no such file or folder")
    if not paths:
        raise ValueError("no images given")
    return paths
