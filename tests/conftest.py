"""Shared test settings: MuJoCo Warp's kernel cache in the repository's git-ignored ``.cache/warp``
(``.ci/run`` warms it before the tests), unless ``WARP_CACHE_PATH`` says otherwise."""

import os
from pathlib import Path

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parents[1] / ".cache" / "warp"))
