"""Shared wire contract of the ABS test cell: DBC loading, AUTOSAR E2E
Profile 2 protection, per-message validity tracking, bus opening and the
typed configuration loader. Both nodes import it; it is written once."""

__all__ = ["__version__"]
__version__ = "0.1.0"
