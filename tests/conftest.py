from __future__ import annotations

import os
import sys
from pathlib import Path

# One thread per library: two cores shared by OpenCV, onnxruntime, torch and pytest made
# the slowest test 13x slower oversubscribed. Set before any of them loads; subprocesses
# (the CLI tests) inherit the environment.
for _var in ("OMP_NUM_THREADS", "OPENCV_FOR_THREADS_NUM", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import cv2  # noqa: E402
import pytest  # noqa: E402

cv2.setNumThreads(1)

sys.path.insert(0, str(Path(__file__).parent))

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("CLEARLANE_SHARED_DATA", REPO.parent / "shared" / "data"))
SAMPLES = REPO / "src" / "clearlane" / "data" / "samples"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not (SHARED / "udacity").is_dir():
        pytest.skip(f"shared data not found at {SHARED}")
    return SHARED


@pytest.fixture(scope="session")
def samples() -> Path:
    return SAMPLES


@pytest.fixture(scope="session")
def rainy_clip_dir(tmp_path_factory) -> Path:
    """``clearlane synth`` of the bundled clip, heavy streaks at -15 degrees: the folder
    (``rainy.mp4``, ``rain_params.json``). Made once; the tests that read it only read it."""
    import subprocess

    out = tmp_path_factory.mktemp("rainy") / "rain"
    clip = SAMPLES / "udacity_clip.mp4"
    cmd = ["synth", str(clip), "-o", str(out), "--preset", "heavy", "--angle", "-15"]
    res = subprocess.run(
        [sys.executable, "-m", "clearlane", *cmd], capture_output=True, text=True, timeout=300
    )
    assert res.returncode == 0, res.stderr
    return out


@pytest.fixture(autouse=True)
def _signal_handlers():
    """A test that runs ``cli.main()`` in process leaves the stopping signals' handlers as
    it found them: an interrupted command exits deaf to a second signal, and a handler
    left behind would outlive the test."""
    import signal

    names = [n for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)]
    before = {n: signal.getsignal(getattr(signal, n)) for n in names}
    yield
    for n, h in before.items():
        if h is not None:
            signal.signal(getattr(signal, n), h)


@pytest.fixture(autouse=True)
def _thread_budget():
    """A test that sets the library's thread budget (``process_clip`` in process sets 1,
    as a batch worker's) leaves it as it found it: under 1, ``run_ahead`` reads in line, and
    a later test of the decoder thread failed by the order the tests ran in."""
    from clearlane import threads

    before = threads.thread_limit()
    yield
    if threads.thread_limit() != before:
        threads.set_threads(before)
        cv2.setNumThreads(1)  # this file's, which set_threads(None) hands back to OpenCV
