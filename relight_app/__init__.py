"""relight's application layer: the ``relight`` command line (and, later, the desktop app)."""
