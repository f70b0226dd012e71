"""Bit-exact integer numpy models of every siftrtl hardware block: the specification the RTL meets."""
from .config import DEFAULT, ConfigError, SiftConfig

__all__ = ["DEFAULT", "ConfigError", "SiftConfig"]
