"""A test instrument, not part of the product: a server started with this folder on its
PYTHONPATH and HBIM_TEST_PROBE=<file> writes, on SIGUSR1, how many objects its Python heap
tracks (after a full collection) to that file, as JSON. A leak test counts objects where the
process's RSS would measure the C allocator's high-water mark and fragmentation."""

import gc
import json
import os
import signal

PROBE = os.environ.get("HBIM_TEST_PROBE")


def _write(*_):
    gc.collect()
    tmp = f"{PROBE}.part"
    with open(tmp, "w") as f:
        json.dump({"objects": len(gc.get_objects())}, f)
    os.replace(tmp, PROBE)


if PROBE:
    signal.signal(signal.SIGUSR1, _write)
