"""The HTTP API, one module per area (ingest, persons, site, sessions, stream, reports, pages).

Routes are thin: check the token, parse the body (``server.parse``), call the store's methods
(``await store.ingest_phone(batch, auto)``, ``store.session(id)``, ...) and the runtime, reply.
"""
