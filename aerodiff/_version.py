"""The installed package's version, for files and messages that record what made them."""

import importlib.metadata as _metadata

try:
    __version__ = _metadata.version("aerodiff")
except _metadata.PackageNotFoundError:  # running from a source tree
    __version__ = "0+unknown"
