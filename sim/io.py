"""Input and output for the command line: images, videos, homographies, JSON and plots.

Every failure a user can cause raises :class:`UserError` (or, for an output path that cannot be
written, :class:`synth.files.OutputError`) with a one-line message; the CLI prints it and exits
non-zero. Outputs are written to a temporary file beside the target and renamed into place only when
complete (:func:`synth.files.atomic_output`, shared with the synthesis flow), so a failed run never
leaves half a file.
"""

from __future__ import annotations

import json
import math
import pathlib

import cv2
import numpy as np

from synth.files import OutputError, atomic_output, check_writable  # re-exported (one implementation)

__all__ = ["UserError", "OutputError", "MIN_INPUT_SIDE", "MAX_IMAGE_PIXELS", "MAX_IMAGE_FILE_BYTES", "image_size",
           "RATIO_RANGE", "check_ratio",
           "DATA", "SAMPLE", "PHOTOS", "bundled", "dense_texture", "resize_frame",
           "load_image", "load_frames", "write_json", "atomic_output", "check_writable", "to_grey_frame"]

#: Images smaller than this (either side) are rejected rather than blown up to the frame size.
MIN_INPUT_SIDE = 16
#: Input images (and video frames) larger than this are refused before they are decoded: a file of a
#: few bytes can claim any size in its header, and decoding allocates what the header claims (a
#: 50-megapixel RGBA 16-bit image is 400 MB; 32000x32000 took 6 GB). The frame is resized to the
#: configuration's size anyway.
MAX_IMAGE_PIXELS = 50_000_000
#: Files whose header :func:`image_size` cannot read are decoded only below this size.
MAX_IMAGE_FILE_BYTES = 256 << 20
DATA = pathlib.Path(__file__).resolve().parent / "data"
SAMPLE = DATA / "coffee.png"
#: The bundled photographs of the evaluation, the FIFO measurements and the system tests.
PHOTOS = ("coffee", "camera", "astronaut", "chelsea", "coins")
VIDEO_EXT = {".avi", ".mp4", ".mkv", ".mov", ".webm", ".mpg", ".mpeg", ".m4v", ".wmv"}


class UserError(Exception):
    """Bad input from the user: printed as one line, exit code 2."""


#: Lowe's ratio test keeps a match when the nearest distance is below ``ratio`` times the second's:
#: at 1 (or more) it keeps nearly every descriptor, at 0 none.
RATIO_RANGE = "in (0, 1)"


def check_ratio(r) -> float:
    """``r`` if it is a usable ratio-test threshold (a finite number, 0 < r < 1), else ValueError: the
    one check of every ratio a user gives (the subcommands' ``--ratio``, a SPACE's ``ratios``)."""
    if not (isinstance(r, (int, float)) and not isinstance(r, bool) and math.isfinite(r) and 0.0 < r < 1.0):
        raise ValueError(f"must be a number {RATIO_RANGE}, got {r!r}")
    return float(r)


def resize_frame(img: np.ndarray, width: int, height: int) -> np.ndarray:
    """``img`` at ``width`` x ``height``: INTER_AREA when shrinking, INTER_LINEAR when enlarging."""
    h, w = img.shape[:2]
    if (w, h) == (width, height):
        return np.ascontiguousarray(img)
    interp = cv2.INTER_AREA if w > width or h > height else cv2.INTER_LINEAR
    return cv2.resize(img, (width, height), interpolation=interp)


def bundled(name: str, size=None) -> np.ndarray:
    """The bundled grey photograph ``sim/data/<name>.png``, resized to ``size`` = (w, h) if given."""
    img = cv2.imread(str(DATA / f"{name}.png"), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise UserError(f"{DATA / name}.png: cannot read the bundled photograph")
    return img if size is None else resize_frame(img, *size)


def dense_texture(width: int = 320, height: int = 240, seed: int = 1, blur: float = 1.8) -> np.ndarray:
    """A synthetic frame full of features (the descriptor engine's worst case): Gaussian noise (mean
    128, sd 60, ``numpy.random.default_rng(seed)``) blurred by ``blur`` pixels with OpenCV, clipped to
    uint8. At 320x240 and the default configuration about 1,800 features and 2,900 descriptors
    (a photograph gives about 1,000 features)."""
    rng = np.random.default_rng(seed)
    noise = rng.normal(128.0, 60.0, (height, width))
    return np.clip(cv2.GaussianBlur(noise, (0, 0), blur), 0, 255).astype(np.uint8)


def to_grey_frame(img: np.ndarray, width: int, height: int, what: str = "image"):
    """Grey uint8 ``(height, width)`` frame from any OpenCV image; returns ``(frame, resized)``."""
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


def _jpeg_size(f):
    f.seek(2)
    for _ in range(10000):                      # segments before the frame header; a bound, not a limit
        b = f.read(1)
        while b == b"\xff":                     # fill bytes before a marker
            b = f.read(1)
        if not b:
            return None
        m = b[0]
        if m == 0x01 or 0xD0 <= m <= 0xD7:      # markers without a length
            continue
        seg = f.read(2)
        if len(seg) < 2:
            return None
        n = int.from_bytes(seg, "big")
        if 0xC0 <= m <= 0xCF and m not in (0xC4, 0xC8, 0xCC):     # SOFn: precision, height, width
            hdr = f.read(5)
            return (int.from_bytes(hdr[3:5], "big"), int.from_bytes(hdr[1:3], "big")) if len(hdr) == 5 else None
        if m in (0xD9, 0xDA) or n < 2:          # end of image / start of scan before any frame header
            return None
        f.seek(n - 2, 1)
    return None


def _tiff_size(f, head):
    order = "little" if head[:2] == b"II" else "big"
    f.seek(int.from_bytes(head[4:8], order))
    count = f.read(2)
    if len(count) < 2:
        return None
    size = {}
    for _ in range(min(int.from_bytes(count, order), 4096)):
        e = f.read(12)
        if len(e) < 12:
            break
        tag, typ = int.from_bytes(e[0:2], order), int.from_bytes(e[2:4], order)
        if tag in (256, 257) and typ in (3, 4):         # ImageWidth, ImageLength: SHORT or LONG
            size[tag] = int.from_bytes(e[8:10] if typ == 3 else e[8:12], order)
    return (size[256], size[257]) if 256 in size and 257 in size else None


def _pnm_size(head):
    """PBM/PGM/PPM (P1-P6) and PFM (PF, Pf): magic, then width and height, with ``#`` comments."""
    tokens, i = [], 2
    while len(tokens) < 2 and i < len(head):
        c = head[i:i + 1]
        if c == b"#":
            j = head.find(b"\n", i)
            i = len(head) if j < 0 else j + 1
        elif c.isspace():
            i += 1
        else:
            j = i
            while j < len(head) and not head[j:j + 1].isspace() and head[j:j + 1] != b"#":
                j += 1
            tokens.append(head[i:j])
            i = j
    try:
        return int(tokens[0]), int(tokens[1])
    except (IndexError, ValueError):
        return None


def image_size(path):
    """``(width, height)`` an image file's header claims, read without decoding it: PNG, JPEG, BMP, TIFF,
    PBM/PGM/PPM/PFM, PAM and WebP; None for another format or a header too damaged to read."""
    with open(path, "rb") as f:
        head = f.read(4096)
        if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR" and len(head) >= 24:
            return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
        if head[:2] == b"\xff\xd8":
            return _jpeg_size(f)
        if head[:2] == b"BM" and len(head) >= 26:
            if int.from_bytes(head[14:18], "little") == 12:         # OS/2 BITMAPCOREHEADER: 16-bit sides
                return int.from_bytes(head[18:20], "little"), int.from_bytes(head[20:22], "little")
            return (abs(int.from_bytes(head[18:22], "little", signed=True)),
                    abs(int.from_bytes(head[22:26], "little", signed=True)))
        if head[:4] in (b"II*\x00", b"MM\x00*"):
            return _tiff_size(f, head)
        if head[:1] == b"P" and head[1:2] in b"123456Ff" and len(head) > 2 and head[2:3].isspace():
            return _pnm_size(head)
        if head[:3] == b"P7\n":                                      # PAM: WIDTH and HEIGHT lines
            kv = dict(ln.split(None, 1) for ln in head.split(b"ENDHDR")[0].splitlines()[1:] if len(ln.split()) == 2)
            try:
                return int(kv[b"WIDTH"]), int(kv[b"HEIGHT"])
            except (KeyError, ValueError):
                return None
        if head[:4] == b"RIFF" and head[8:12] == b"WEBP" and len(head) >= 30:
            chunk = head[12:16]
            if chunk == b"VP8 ":
                return int.from_bytes(head[26:28], "little") & 0x3FFF, int.from_bytes(head[28:30], "little") & 0x3FFF
            if chunk == b"VP8L":
                bits = int.from_bytes(head[21:25], "little")
                return (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
            if chunk == b"VP8X":
                return int.from_bytes(head[24:27], "little") + 1, int.from_bytes(head[27:30], "little") + 1
    return None


def _check_image_file(p: pathlib.Path, what: str) -> None:
    """Refuse, before decoding, an image whose header claims more than :data:`MAX_IMAGE_PIXELS` (or, in a
    format whose header is not read here, a file over :data:`MAX_IMAGE_FILE_BYTES`)."""
    try:
        size = image_size(p)
        nbytes = p.stat().st_size
    except OSError as e:
        raise UserError(f"{what}: cannot read ({e.strerror or e})") from None
    if size is None:
        if nbytes > MAX_IMAGE_FILE_BYTES:
            raise UserError(f"{what}: {nbytes:,} bytes in a format whose size is not checked before decoding; "
                            f"the limit is {MAX_IMAGE_FILE_BYTES >> 20} MiB")
        return
    _check_pixels(*size, what)


def _check_pixels(w: int, h: int, what: str) -> None:
    if w * h > MAX_IMAGE_PIXELS:
        raise UserError(f"{what}: {w}x{h} is {w * h / 1e6:,.1f} megapixels, over the limit of "
                        f"{MAX_IMAGE_PIXELS / 1e6:g} megapixels (sim.io.MAX_IMAGE_PIXELS)")


def _cv2_error(what: str, e) -> UserError:
    detail = (getattr(e, "err", None) or str(e)).strip().splitlines()
    return UserError(f"{what}: OpenCV cannot decode it" + (f" ({detail[-1]})" if detail else ""))


def load_image(path, width: int, height: int):
    """Read an image file as a grey ``(height, width)`` uint8 frame; returns ``(frame, resized)``.
    Its size is checked from its header before it is decoded (:data:`MAX_IMAGE_PIXELS`)."""
    p = pathlib.Path(path)
    if not p.exists():
        raise UserError(f"{path}: no such file")
    if p.is_dir():
        raise UserError(f"{path}: is a directory, not an image")
    _check_image_file(p, str(path))
    try:
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    except cv2.error as e:
        raise _cv2_error(str(path), e) from None
    if img is None:
        raise UserError(f"{path}: not an image OpenCV can read")
    return to_grey_frame(img, width, height, str(path))


def load_frames(paths, width: int, height: int, max_frames: int | None = None):
    """Frames from images and/or videos, in order; returns ``(frames, notes)``.

    Videos are read with OpenCV; ``max_frames`` caps the total. ``notes`` says which inputs were
    resized. Raises :class:`UserError` for an unreadable input or when no frame results."""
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
            try:
                cap = cv2.VideoCapture(str(p))
            except cv2.error as e:
                raise _cv2_error(str(path), e) from None
            try:
                if not cap.isOpened():
                    raise UserError(f"{path}: not a video OpenCV can read")
                # the container's frame size, before a frame is decoded (0 when it does not say)
                _check_pixels(int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
                              str(path))
                n = 0
                while max_frames is None or len(frames) < max_frames:
                    try:
                        ok, img = cap.read()
                    except cv2.error as e:
                        raise _cv2_error(f"{path} frame {n}", e) from None
                    if not ok:
                        break
                    f, resized = to_grey_frame(img, width, height, f"{path} frame {n}")
                    frames.append(f)
                    n += 1
            finally:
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
