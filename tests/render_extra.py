"""The skip marker of tests that need the ``render`` extra (ai-edge-litert and the BlazePose model file)."""

from __future__ import annotations

import pytest

from dwbench.data import blazepose
from dwbench.errors import DwbenchError


def has_extra() -> bool:
    try:
        blazepose.model_path()
    except DwbenchError:
        return False
    return True


needs_extra = pytest.mark.skipif(not has_extra(), reason="the 'render' extra (ai-edge-litert + the model) is "
                                                          "not installed")
