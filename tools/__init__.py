"""Tools around the library, not parts of it: the benchmarks behind ``fsnet bench`` (fsnet.tools.bench), the paper's
studies behind ``fsnet experiment`` and their publication to docs/studies (fsnet.tools.experiments), and the generator
of docs/results.md (fsnet.tools.results_doc).

Tools import ``shared`` and never a service; neither ``shared`` nor any service module imports a tool, except
the command functions of the ``fsnet`` CLI (services/cli.py and the services' cli modules), which import them
lazily, inside the command that runs them (tests/test_architecture.py holds this).
"""
