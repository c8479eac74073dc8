"""The package's version, and the versions of what produced a result."""

from __future__ import annotations

import platform

__version__ = "0.1.0"


def software_versions() -> dict:
    """Versions of what produced a result (stored with every recording and result)."""
    import numpy as np
    import pinocchio as pin

    return {
        "efb_pin": __version__,
        "pinocchio": pin.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }
