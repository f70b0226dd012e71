"""Input and output for the command line: images, videos, homographies, JSON and plots.

Every failure a user can cause raises :class:`UserError` (or, for an output path that cannot be
written, :class:`synth.files.OutputError`) with a one-line message; the CLI prints it and exits
non-zero. Outputs are written to a temporary file beside the target and renamed into place only when
complete (:func:`synth.files.atomic_output`, shared with the synthesis flow), so a failed run never
leaves half a file.
"""

from __future__ import annotations

import json
import pathlib

import numpy as np

from synth.files import OutputError, atomic_output, check_writable  # noqa: F401  (one implementation)

__all__ = ["UserError", "OutputError", "MIN_INPUT_SIDE", "DATA", "SAMPLE", "PHOTOS", "bundled", "dense_texture", "resize_frame",
           "load_image", "load_frames", "write_json", "atomic_output", "check_writable", "to_grey_frame"]

#: Images smaller than this (either side) are rejected rather than blown up to the frame size.
MIN_INPUT_SIDE = 16
DATA = pathlib.Path(__file__).resolve().parent / "data"
SAMPLE = DATA / "coffee.png"
#: The bundled photographs of the evaluation, the FIFO measurements and the system tests.
PHOTOS = ("coffee", "camera", "astronaut", "chelsea", "coins")
VIDEO_EXT = {".avi", ".mp4", ".mkv", ".mov", ".webm", ".mpg", ".mpeg", ".m4v", ".wmv"}


class UserError(Exception):
    """Bad input from the user: printed as one line, exit code 2."""


def resize_frame(img: np.ndarray, width: int, height: int) -> np.ndarray:
    """``img`` at ``width`` x ``height``: INTER_AREA when shrinking, INTER_LINEAR when enlarging."""
    import cv2

    h, w = img.shape[:2]
    if (w, h) == (width, height):
        return np.ascontiguousarray(img)
    interp = cv2.INTER_AREA if w > width or h > height else cv2.INTER_LINEAR
    return cv2.resize(img, (width, height), interpolation=interp)


def bundled(name: str, size=None) -> np.ndarray:
    """The bundled grey photograph ``sim/data/<name>.png``, resized to ``size`` = (w, h) if given."""
    import cv2

    img = cv2.imread(str(DATA / f"{name}.png"), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise UserError(f"{DATA / name}.png: cannot read the bundled photograph")
    return img if size is None else resize_frame(img, *size)


def dense_texture(width: int = 320, height: int = 240, seed: int = 1, blur: float = 1.8) -> np.ndarray:
    """A synthetic frame full of features (the descriptor engine's worst case): Gaussian noise (mean
    128, sd 60, ``numpy.random.default_rng(seed)``) blurred by ``blur`` pixels with OpenCV, clipped to
    uint8. At 320x240 and the default configuration about 1,800 features and 2,900 descriptors
    (a photograph gives about 1,000 features)."""
    import cv2

    rng = np.random.default_rng(seed)
    noise = rng.normal(128.0, 60.0, (height, width))
    return np.clip(cv2.GaussianBlur(noise, (0, 0), blur), 0, 255).astype(np.uint8)


def to_grey_frame(img: np.ndarray, width: int, height: int, what: str = "image"):
    """Grey uint8 ``(height, width)`` frame from any OpenCV image; returns ``(frame, resized)``."""
    import cv2

    if img is None or not hasattr(img, "shape") or img.size == 0:
        raise UserError(f"{what}: not an image")
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code) if img.shape[2] in (3, 4) else img[..., 0]
    if img.ndim != 2:
        raise UserError(f"{what}: unsupported image shape {img.shape}")
    if img.dtype != np.uint8:
        if img.dtype == np.uint16:
            img = (img >> 8).astype(np.uint8)
        elif np.issubdtype(img.dtype, np.floating):
            img = np.clip(img * (255.0 if img.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
        else:
            img = np.clip(img, 0, 255).astype(np.uint8)
    h, w = img.shape
    if min(h, w) < MIN_INPUT_SIDE:
        raise UserError(f"{what}: {w}x{h} is too small (each side must be at least {MIN_INPUT_SIDE} pixels)")
    return resize_frame(img, width, height), (w, h) != (width, height)


def load_image(path, width: int, height: int):
    """Read an image file as a grey ``(height, width)`` uint8 frame; returns ``(frame, resized)``."""
    import cv2

    p = pathlib.Path(path)
    if not p.exists():
        raise UserError(f"{path}: no such file")
    if p.is_dir():
        raise UserError(f"{path}: is a directory, not an image")
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise UserError(f"{path}: not an image OpenCV can read")
    return to_grey_frame(img, width, height, str(path))


def load_frames(paths, width: int, height: int, max_frames: int | None = None):
    """Frames from images and/or videos, in order; returns ``(frames, notes)``.

    Videos are read with OpenCV; ``max_frames`` caps the total. ``notes`` says which inputs were
    resized. Raises :class:`UserError` for an unreadable input or when no frame results."""
    import cv2

    if max_frames is not None and max_frames < 1:
        raise UserError(f"--frames must be >= 1, got {max_frames}")
    frames, notes = [], []
    for path in paths:
        if max_frames is not None and len(frames) >= max_frames:
            break
        p = pathlib.Path(path)
        if not p.exists():
            raise UserError(f"{path}: no such file")
        if p.suffix.lower() in VIDEO_EXT:
            cap = cv2.VideoCapture(str(p))
            if not cap.isOpened():
                raise UserError(f"{path}: not a video OpenCV can read")
            n = 0
            while max_frames is None or len(frames) < max_frames:
                ok, img = cap.read()
                if not ok:
                    break
                f, resized = to_grey_frame(img, width, height, f"{path} frame {n}")
                frames.append(f)
                n += 1
            cap.release()
            if n == 0:
                raise UserError(f"{path}: video has no readable frame")
            notes.append({"input": str(path), "frames": n, "resized": bool(resized)})
        else:
            f, resized = load_image(p, width, height)
            frames.append(f)
            notes.append({"input": str(path), "frames": 1, "resized": resized})
    if not frames:
        raise UserError("no input frame")
    return frames, notes


def jsonable(o):
    """``json`` ``default=``: numpy scalars and arrays, sets and paths as JSON values."""
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (tuple, set)):
        return list(o)
    if isinstance(o, pathlib.Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def write_json(path, obj) -> None:
    with atomic_output(path) as tmp:
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=1, default=jsonable)
            f.write("\n")
