"""Suite-wide settings: headless plots, interpreted CasADi (no background compiles), and an
isolated cache directory per test session."""

import os
import tempfile

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("TACTER_CODEGEN", "0")
os.environ.setdefault("TACTER_CACHE_DIR", tempfile.mkdtemp(prefix="tacter_test_cache_"))
