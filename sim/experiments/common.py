"""What the experiments share: bundled inputs, configurations as user errors, Verilator runs, a process pool."""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from golden.config import ConfigError, SiftConfig
from golden.descriptor import DEFAULT_PARAMS

from ..io import UserError, bundled, check_writable

__all__ = ["photo", "worst_case_frames", "make_config", "run_verilator", "eval_task", "pool_map", "out_dir"]


def photo(name: str, w: int, h: int) -> np.ndarray:
    return bundled(name, (w, h))


def worst_case_frames(w: int, h: int, seed: int = 0) -> dict:
    """Dense-texture inputs: uniform noise, sim/data/brick.png and a checkerboard of 4-pixel squares."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    return {"noise": rng.integers(0, 256, (h, w), dtype=np.uint8),
            "brick": photo("brick", w, h),
            "checker": np.where(((xx // 4) + (yy // 4)) % 2 == 0, 32, 224).astype(np.uint8)}


def make_config(**kw) -> SiftConfig:
    try:
        return SiftConfig(**kw)
    except ConfigError as e:
        raise UserError(f"bad configuration: {e}") from None


def run_verilator(frames, cfg):
    # heavy: kept off `siftrtl --help` (which imports this module): sim.system: amaranth.sim
    from ..system import run_frames
    try:
        run = run_frames(frames, cfg, backend="verilator")
    except Exception as e:
        from ..backends.verilator import VerilatorBuildError, VerilatorNotFound  # heavy: as run_frames
        if isinstance(e, (VerilatorNotFound, VerilatorBuildError)):
            raise UserError(f"verilator: {str(e).splitlines()[0]}") from None
        raise
    if run.stop_reason != "done":
        raise UserError(f"simulation stopped early ({run.stop_reason})")
    return run



# worker tasks are module-level functions: a process pool pickles them
def eval_task(task):
    """``(name, cfg, params or None, set_name, images or None, transforms or None)`` -> ``(name, result,
    seconds)`` of :func:`sim.experiments.evaluate.evaluate` (golden and OpenCV at every ratio)."""
    # heavy: kept off `siftrtl --help` (which imports this module): evaluate: datasets, skimage
    from .evaluate import evaluate
    name, cfg, params, set_name, images, transforms = task
    t0 = time.perf_counter()
    res = evaluate(set_name, images=images, transforms=transforms, cfg=cfg,
                   params=DEFAULT_PARAMS if params is None else params, progress=False)
    return name, res, time.perf_counter() - t0


def pool_map(fn, tasks, workers):
    if workers <= 1 or len(tasks) <= 1:
        for t in tasks:
            yield fn(t)
        return
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks))) as ex:
        yield from ex.map(fn, tasks)


def out_dir(path) -> Path:
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"--out {path}: cannot create directory ({e.strerror or e})") from None
    if not out.is_dir():
        raise UserError(f"--out {path}: not a directory")
    check_writable(str(out / "report.json"))
    return out


def _workers(n):
    if n is None or n < 1:
        raise UserError(f"--workers must be >= 1, got {n}")
    return n
