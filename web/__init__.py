"""What a person looks at: the live map (``web/livemap/``, a viser server), the values it draws
(``views.py``), the adapter from the server's runtime and store to those values (``adapter.py``),
and the pages and scripts the server sends (``templates/``, ``phone.html``/``phone.js``).
Nothing here runs a tracker; the map reads copies.
"""
