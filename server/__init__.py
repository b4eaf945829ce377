"""The service: phones and UWB streamed in over HTTP, one tracker per person, every session in SQLite.

``app`` composes it (FastAPI); ``routes/`` are thin HTTP handlers; ``parse`` turns bodies into
``batches``; ``store/`` keeps everything (and owns its transactions); ``runtime/`` runs the trackers;
``prometheus`` serves ``/metrics``; ``reports/`` builds session reports. The command line is ``cli/``.
"""
