"""tablesim's version, recorded in every dataset and report it writes."""

__version__ = "0.1.0"
