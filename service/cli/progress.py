"""The command line's progress bar: tqdm on stderr, fed by the pipeline's (stage, fraction)
callbacks."""

from __future__ import annotations

import sys

from tqdm import tqdm

BAR_FORMAT = "{desc:<14} |{bar}| {n:.0f}% {elapsed}"


class Progress:
    """A bar of 0-100 % named by the stage; ``enabled`` False: no bar at all (``-q``)."""

    def __init__(self, enabled: bool):
        self.bar = None
        if enabled:
            self.bar = tqdm(total=100, file=sys.stderr, unit="%", bar_format=BAR_FORMAT)

    def __call__(self, stage: str, frac: float) -> None:
        if self.bar is not None:
            self.bar.set_description_str(stage)
            self.bar.n = round(100 * frac)
            self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
