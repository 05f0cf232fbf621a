"""The HTTP API (FastAPI): the app and its edge (bounds, headers, limits), the routes, the
caller's key and the job a path names, the response bodies, uploads streamed to disk."""
