"""Test-wide settings: nothing downloads, rendering caches somewhere writable."""

import os
import tempfile

os.environ.setdefault("DRAKE_ALLOW_NETWORK", "meshcat")
os.environ.setdefault("MPLBACKEND", "Agg")
# VTK/Mesa honour XDG_CACHE_HOME only if the folder exists.
_cache = os.environ.setdefault("XDG_CACHE_HOME", os.path.join(tempfile.gettempdir(), "dexter_drake_cache"))
os.makedirs(_cache, exist_ok=True)
