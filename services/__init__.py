"""The three services (render, train, infer) and the ``fsnet`` command that composes them.

Services import ``shared`` and never each other; ``services/cli.py`` is the one place that
knows all of them.
"""
