"""Process-wide switches for reproducible runs (``JDOF_DETERMINISTIC=1`` or ``deterministic: true``).

Stages derive their own RNGs from the manifest seed and the part id; this module only sets the
global switches that third-party code reads (torch's deterministic algorithms, thread counts).
"""

from __future__ import annotations

import os
import sys


def configure(deterministic: bool, seed: int) -> None:
    """Apply the deterministic switches if torch is already imported (never import it here)."""
    if not deterministic:
        return
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.use_deterministic_algorithms(True)
        torch.manual_seed(seed)
