from __future__ import annotations

from pathlib import Path

import pytest

_REPO = Path(__file__).resolve().parents[1]


def _find_shared_data() -> Path | None:
    for c in (_REPO.parent / "shared" / "data", Path.cwd().parent / "shared" / "data"):
        if c.is_dir():
            return c
    return None


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The folder of real scans (../shared/data); tests using it skip when it is absent."""
    d = _find_shared_data()
    if d is None:
        pytest.skip("../shared/data not found: real-scan test skipped (the project ships procedural shapes)")
    return d
