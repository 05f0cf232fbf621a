"""The committed API contract: ``openapi.yaml`` is the document the app generates.

.venv/bin/python -m service.api.openapi > openapi.yaml   # regenerate after an API change
"""

from __future__ import annotations

import sys

import yaml

from service.api.app import create_app
from service.settings import Settings


def document() -> dict:
    return create_app(Settings(DATA_DIR="/tmp/hbim-openapi")).openapi()


def dump(doc: dict) -> str:
    return yaml.safe_dump(doc, sort_keys=False, allow_unicode=True, width=100)


if __name__ == "__main__":
    sys.stdout.write(dump(document()))
