"""bikc: BiKC+ bimanual keypose-conditioned consistency policies."""
from __future__ import annotations

__version__ = "0.1.0"
