"""What produces or sends data: the phone logger with its spool (:mod:`~loggers.phone_logger`),
``humantrack replay`` (:mod:`~loggers.replay`), the UWB master bridge (:mod:`~loggers.uwb_bridge`),
the load generator (:mod:`~loggers.load`) and the warehouse simulator (:mod:`loggers.sim`).

Nothing here imports :mod:`server`: these are the server's clients. The commands that consume
recordings (``track``, ``anchors``, ``bench``, ``simulate``) are in :mod:`server.cli`.
"""
