"""``sensor_msgs/Image`` and ``CompressedImage`` messages: grey thumbnails for the still search, files to write.

Raw images are read in the encodings ``mono8``, ``mono16``, ``rgb8``, ``bgr8``, ``rgba8`` and
``bgra8``; a raw image is written as PNG, a compressed one as the bytes it holds (``.jpg`` or
``.png`` after its ``format``).
"""

from __future__ import annotations

import numpy as np

THUMBNAIL_WIDTH = 64
"""[px] Width of the thumbnail whose largest cell change tells a still camera view (block means damp the noise)."""
_CHANNELS = {"mono8": (1, np.uint8), "mono16": (1, np.uint16), "rgb8": (3, np.uint8), "bgr8": (3, np.uint8),
             "rgba8": (4, np.uint8), "bgra8": (4, np.uint8)}
ENCODINGS = tuple(_CHANNELS)


class ImageMessageError(ValueError):
    """An image message that cannot be decoded (unknown encoding, wrong size, not an image)."""


def pixels(msg) -> np.ndarray:
    """(h, w) or (h, w, 3) BGR pixels of an image message, uint8 or uint16."""
    import cv2  # OpenCV: only when images are read

    if hasattr(msg, "encoding"):
        if msg.encoding not in _CHANNELS:
            raise ImageMessageError(f"image encoding '{msg.encoding}' is not one of {', '.join(ENCODINGS)}")
        channels, dtype = _CHANNELS[msg.encoding]
        row = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.step)
        size = msg.width * channels * np.dtype(dtype).itemsize
        image = row[:, :size].copy().view(dtype if not msg.is_bigendian else np.dtype(dtype).newbyteorder(">"))
        image = image.reshape(msg.height, msg.width, channels).astype(dtype)
        if channels == 1:
            return image[..., 0]
        image = image[..., :3]
        return image[..., ::-1].copy() if msg.encoding.startswith("rgb") else image
    image = cv2.imdecode(np.frombuffer(bytes(msg.data), dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ImageMessageError(f"the compressed image ({msg.format}) cannot be decoded")
    return image[..., :3] if image.ndim == 3 else image


def thumbnail(msg) -> np.ndarray:
    """(h, THUMBNAIL_WIDTH) grey block means of an image message in [0, 1]."""
    import cv2

    image = pixels(msg)
    scale = 65535.0 if image.dtype == np.uint16 else 255.0
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    h = max(1, round(grey.shape[0] * THUMBNAIL_WIDTH / grey.shape[1]))
    return cv2.resize(grey.astype(np.float32) / scale, (THUMBNAIL_WIDTH, h), interpolation=cv2.INTER_AREA)


def image_file(msg) -> tuple[str, bytes]:
    """(extension, bytes) of the file that holds an image message: PNG for raw, the message's own bytes otherwise."""
    import cv2

    if hasattr(msg, "encoding"):
        ok, data = cv2.imencode(".png", pixels(msg))
        if not ok:
            raise ImageMessageError("the image cannot be encoded as PNG")
        return ".png", data.tobytes()
    return (".png" if "png" in msg.format.lower() else ".jpg"), bytes(msg.data)
