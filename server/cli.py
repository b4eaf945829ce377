"""The ``humantrack`` command: one dispatcher, each subcommand in the module that owns it.

A subcommand module defines ``add_arguments(parser: argparse.ArgumentParser) -> None`` and
``run(args: argparse.Namespace) -> int``. Modules are imported only when their command runs, so
``humantrack track`` does not pay for FastAPI or viser.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: command -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("web.demo", "server, live map and simulated workers on an embedded SQLite"),
    "serve": ("server.serve", "run the HTTP server (ingest, API, live map)"),
    "track": ("loggers.offline", "track a recording offline and write the track CSV"),
    "anchors": ("loggers.anchors_cli", "anchor self-calibration from inter-anchor ranges"),
    "bench": ("loggers.bench", "accuracy and throughput benchmark on simulated and real data"),
    "simulate": ("loggers.sim_cli", "write a simulated recording (phone JSONL, UWB CSV, site, truth)"),
    "report": ("server.report_cli", "write a session's HTML report from the store"),
    "load": ("loggers.load", "load generator: N simulated phones and tags against a server"),
    "replay": ("loggers.replay", "stream a recording to a server"),
    "import": ("server.import_cli", "store a recording in a server's SQLite file with its own times"),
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


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
