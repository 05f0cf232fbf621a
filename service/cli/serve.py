"""``hbim-symmetry serve``: the HTTP service with its job store and workers."""

from __future__ import annotations

import os
import sys
from pathlib import Path

# in-flight requests get this long to finish at shutdown
GRACEFUL_SHUTDOWN_S = 5


def run(args) -> int:
    import uvicorn  # the server's stack (FastAPI, uvicorn, pydantic-settings): only for serve

    from service.api.app import create_app
    from service.settings import Settings

    if args.data_dir:
        os.environ["HBIM_DATA_DIR"] = str(Path(args.data_dir).resolve())
    os.environ["HBIM_HOST"], os.environ["HBIM_PORT"] = args.host, str(args.port)
    settings = Settings()
    settings.check_open_mode()
    if not settings.api_keys:
        print(f"hbim-symmetry: no HBIM_API_KEYS: serving OPEN (no authentication) on {args.host} only", file=sys.stderr)
    mode = f"{settings.worker_count} local worker process(es)" if settings.QUEUE == "local" else "Celery workers"
    print(
        f"hbim-symmetry: http://{args.host}:{args.port}/v1  data in {settings.DATA_DIR}  jobs on {mode}",
        file=sys.stderr,
    )
    uvicorn.run(
        create_app(settings),
        host=args.host,
        port=args.port,
        log_level="warning",
        timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_S,
    )
    return 0


def add(sub) -> None:
    v = sub.add_parser("serve", help="run the HTTP service (embedded job store and workers)")
    v.add_argument("--host", default="127.0.0.1")
    v.add_argument("--port", type=int, default=8000)
    v.add_argument(
        "--data-dir", default=None, help="uploads, artifacts and the job store (default: HBIM_DATA_DIR or ./data)"
    )
    v.set_defaults(func=run)
