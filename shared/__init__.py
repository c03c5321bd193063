"""The library the FS-Net services share: geometry, categories, messages, transport.

Nothing in ``shared`` imports a service; the services under ``services/`` import
``shared`` and never each other.
"""

__version__ = "0.1.0"
