"""Errors a user can cause and fix. Tools print them as one line, without a traceback."""

from __future__ import annotations


class BikcError(Exception):
    """Base of every user-facing bikc error: the message says what is wrong and how to fix it."""


class ConfigError(BikcError):
    """A config file, override or component node is wrong (unknown key, wrong type, bad value)."""


class RegistryError(BikcError):
    """A registry lookup or registration failed (unknown name, duplicate name, missing config)."""


class PluginError(BikcError):
    """A plugin file, module or entry point failed to load."""
