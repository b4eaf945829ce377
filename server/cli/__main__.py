"""``python -m server.cli``: the ``humantrack`` command."""

from server.cli import main

raise SystemExit(main())
