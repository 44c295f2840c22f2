"""race's version and the version of the output schemas it writes."""

__version__ = "0.1.0"
SCHEMA_VERSION = 1
