"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """``../shared`` (real motion, fixtures, specs); tests that need it skip where it is absent."""
    if not SHARED.is_dir():
        pytest.skip("../shared is not available")
    return SHARED


@pytest.fixture(scope="session")
def motion_dir(shared_dir) -> Path:
    d = shared_dir / "data" / "h36m_motion"
    if not (d / "S9.npz").exists():
        pytest.skip("../shared/data/h36m_motion is not available")
    return d


@pytest.fixture
def one_torch_thread():
    """Tiny networks: a second torch thread only adds contention on a shared 2-core machine."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
