"""``motionmanifold serve RUN``: live control in the browser.

A thin layer over the public API (``motionmanifold.api``, the only part of the package it calls):
:mod:`.stage` steps every session's characters as one batch on the server's own 60 Hz clock,
:mod:`.protocol` says what crosses the WebSocket, :mod:`.app` is the FastAPI application that
serves the page (``web/``) and the stream, and :mod:`.options` holds the limits.
"""
