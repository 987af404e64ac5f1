from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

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
