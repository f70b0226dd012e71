import functools
import os

import pytest

from sim.backends.verilator import VerilatorNotFound, find_verilator
from sim.io import DATA, PHOTOS  # noqa: F401  (re-exported for the tests)
from sim.io import bundled as photo  # a bundled grey photograph, optionally resized to (w, h)


@pytest.fixture(scope="session")
def photos():
    return {n: photo(n) for n in PHOTOS}


def needs_verilator(fn=None):
    """The bundled Verilator binary must be there: skip with the reason when it is not, except under CI
    (``CI=true``, which installs it), where a missing Verilator fails the test instead of hiding it.
    Call it at the top of a test, or use it as a decorator."""
    def check():
        try:
            find_verilator()
        except VerilatorNotFound as e:
            if os.environ.get("CI", "").lower() == "true":
                pytest.fail(f"CI=true but the Verilator backend is missing: {e}")
            pytest.skip(f"needs the Verilator backend: {e}")

    if fn is None:
        return check()

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        check()
        return fn(*args, **kwargs)
    return wrapper


async def take_held_output(ctx, dut):
    """Let the sink take the output waiting on ``dut.o`` (``ready`` for one cycle, then low again);
    returns ``(o.valid, busy)`` one cycle later."""
    ctx.set(dut.o.ready, 1)
    await ctx.tick()
    ctx.set(dut.o.ready, 0)
    await ctx.tick()
    return ctx.get(dut.o.valid), ctx.get(dut.busy)
