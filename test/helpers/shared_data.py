"""
The real recordings in ``../shared/data`` beside the repository (read only, never copied).

``MOTION_MODEL_SHARED_DATA`` names the folder when the checkout lives elsewhere. A missing
recording skips the test with its path on a contributor's machine; where the data must be
there (``MOTION_MODEL_REQUIRE_SHARED_DATA=1``, set by ``.ci/run``) it fails the test, so that
CI never counts a skipped real-data test as passed.
"""

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SHARED = Path(os.environ.get('MOTION_MODEL_SHARED_DATA', REPO.parent / 'shared' / 'data'))
NEATO_BAG = SHARED / 'neato_mac_first_floor'


def require(path: Path) -> Path:
    """Return ``path`` if it exists; otherwise skip the test, or fail it where data is required."""
    if not path.exists():
        message = f'real recording not present at {path}'
        if os.environ.get('MOTION_MODEL_REQUIRE_SHARED_DATA') == '1':
            pytest.fail(message + ' (MOTION_MODEL_REQUIRE_SHARED_DATA=1)')
        pytest.skip(message)
    return path
