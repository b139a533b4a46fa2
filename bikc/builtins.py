"""Import every built-in component so it registers itself. The tools import this (through
``bikc.plugins.load_plugins``); ``import bikc`` alone registers nothing and loads no plugin."""

from __future__ import annotations

import bikc.envs  # noqa: F401
import bikc.keyposes.identifiers  # noqa: F401
import bikc.keyposes.merging  # noqa: F401
import bikc.keyposes.rules  # noqa: F401
import bikc.keyposes.vlm  # noqa: F401
import bikc.models.encoders  # noqa: F401
import bikc.models.heads  # noqa: F401
import bikc.models.networks  # noqa: F401
