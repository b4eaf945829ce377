"""``humantrack serve``: the HTTP server (ingest, API, live map) under uvicorn.

Settings come from ``HUMANTRACK_*`` environment variables, then these options. With no token
configured, a write and a read token are generated into the data folder on first start and printed.
"""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

from server.config import Settings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--db", type=Path, help="SQLite file (default data/humantrack.db)")
    parser.add_argument("--host", help="address to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, help="HTTP port (default 8000)")
    parser.add_argument(
        "--map-port",
        type=int,
        help="internal live map port on 127.0.0.1 (default 8080; the map is served at /map/ behind the"
        " read token; 0: no map)",
    )
    parser.add_argument("--site", type=Path, help="site JSON to load (stored, replaces the stored site)")
    parser.add_argument("--token", help="write token (default: generated into the data folder)")
    parser.add_argument("--read-token", help="read-only token (default: generated into the data folder)")
    parser.add_argument(
        "--no-auth", action="store_true", help="accept requests without a token (testing only)"
    )
    parser.add_argument(
        "--no-auto-register", action="store_true", help="refuse phones and tags not registered"
    )
    parser.add_argument("--ssl-certfile", type=Path)
    parser.add_argument("--ssl-keyfile", type=Path)
    parser.add_argument(
        "--webhook",
        action="append",
        metavar="URL",
        help="POST every safety event here (repeatable; issue 11)",
    )
    parser.add_argument(
        "--ingest-workers",
        type=int,
        help="HTTP ingest processes sharing --ingest-port (default 0: ingest in the main process only)",
    )
    parser.add_argument("--ingest-port", type=int, help="port of the ingest processes (default --port + 1)")
    parser.add_argument(
        "--tracker-workers", type=int, help="tracker processes, persons sharded over them (default 1)"
    )
    parser.add_argument("--log-level", default="warning", help="uvicorn log level (default warning)")


def settings_from_args(args: argparse.Namespace) -> Settings:
    """Environment first, then the command line."""
    overrides = {
        "db": args.db,
        "host": args.host,
        "port": args.port,
        "map_port": args.map_port,
        "site": args.site,
        "token": args.token,
        "read_token": args.read_token,
        "ssl_certfile": args.ssl_certfile,
        "ssl_keyfile": args.ssl_keyfile,
        "auth": False if args.no_auth else None,
        "auto_register": False if args.no_auto_register else None,
        "ingest_workers": getattr(args, "ingest_workers", None),
        "ingest_port": getattr(args, "ingest_port", None),
        "tracker_workers": getattr(args, "tracker_workers", None),
        "webhooks": tuple(args.webhook) if getattr(args, "webhook", None) else None,  # issue 11
    }
    return Settings.from_env(**overrides)


def _attach_live_map(app: object, settings: Settings) -> None:
    """Let web/livemap.py attach the map through the app's startup hook, if it offers ``attach``."""
    if settings.map_port <= 0 or importlib.util.find_spec("web.livemap") is None:
        return
    import web.livemap as livemap

    attach = getattr(livemap, "attach", None)
    if callable(attach):
        attach(app, settings)


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from server.app import create_app, tune_process

    settings = settings_from_args(args).with_tokens(announce=True)
    tune_process(settings)
    app = create_app(settings)
    _attach_live_map(app, settings)
    scheme = "https" if settings.ssl_certfile else "http"
    print(
        f"humantrack: serving on {scheme}://{settings.host}:{settings.port} (store {settings.db})", flush=True
    )
    if settings.ingest_workers > 0:
        print(
            f"humantrack: {settings.ingest_workers} ingest processes on {scheme}://{settings.host}:"
            f"{settings.ingest_port_used}/api/v1/ingest/ (point phones and bridges there)",
            flush=True,
        )
    if settings.auth:
        print(
            f"humantrack: Sensor Logger push URL: {scheme}://<this-host>:{settings.port}"
            f"/api/v1/ingest/sensorlogger?token={settings.token}",
            flush=True,
        )
    uvicorn.run(
        app,
        host=settings.host,
        port=settings.port,
        ssl_certfile=str(settings.ssl_certfile) if settings.ssl_certfile else None,
        ssl_keyfile=str(settings.ssl_keyfile) if settings.ssl_keyfile else None,
        log_level=args.log_level,
        access_log=False,
    )
    return 0
