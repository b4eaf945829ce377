"""The ``humantrack`` command line: one module per command, and the only place that composes
tracker, loggers, server and web.

Commands that consume recordings or run the system live here (``track``, ``anchors``, ``bench``,
``simulate``, ``report``, ``serve``, ``demo``); the data producers (``load``, ``replay``,
``uwb-bridge``) are in :mod:`loggers`, which this dispatcher also runs. A command module defines
``add_arguments(parser: argparse.ArgumentParser) -> None`` and ``run(args: argparse.Namespace) -> int``. Modules are imported only when their command runs, so
``humantrack track`` does not pay for FastAPI or viser.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: command -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("server.cli.demo", "server, live map and simulated workers on an embedded SQLite"),
    "serve": ("server.cli.serve", "run the HTTP server (ingest, API, live map)"),
    "track": ("server.cli.track", "track a recording offline and write the track CSV"),
    "anchors": ("server.cli.anchors", "anchor self-calibration from inter-anchor ranges"),
    "bench": ("server.cli.bench", "accuracy and throughput benchmark on simulated and real data"),
    "simulate": ("server.cli.simulate", "write a simulated recording (phone JSONL, UWB CSV, site, truth)"),
    "report": ("server.cli.report", "write a session's HTML report from the store"),
    "import": ("server.cli.import_", "store a recording in a server's SQLite file with its own times"),
    "load": ("loggers.load", "load generator: N simulated phones and tags against a server"),
    "replay": ("loggers.replay", "stream a recording to a server"),
    "uwb-bridge": (
        "loggers.uwb_bridge",
        "read a UWB master (DWM1001 shell, ranges CSV) and post to a server",
    ),
}


def _usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: humantrack COMMAND [options]", "", "commands:"]
    lines += [f"  {name:<{width}}  {help_}" for name, (_, help_) in COMMANDS.items()]
    lines += ["", "humantrack COMMAND --help shows a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    if argv[0] in ("-V", "--version"):
        from importlib.metadata import version

        print(f"humantrack {version('humantrack')}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"humantrack: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module_name, help_ = COMMANDS[name]
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(prog=f"humantrack {name}", description=help_)
    module.add_arguments(parser)
    args = parser.parse_args(rest)
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt:
        return 130
