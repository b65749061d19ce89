"""The project's messages: `logging` under the ``uav_marl`` logger, shown as ``uav-marl: ...``
on stderr.

Modules log through ``logging.getLogger(__name__)``; this module gives the ``uav_marl`` logger
one handler that writes to whatever ``sys.stderr`` is at the time (so captured streams see
it), at INFO. Reconfigure it like any logger, e.g.
``logging.getLogger("uav_marl").setLevel(logging.WARNING)`` to keep only warnings.
"""

from __future__ import annotations

import logging
import sys

LOGGER_NAME = "uav_marl"


class StderrHandler(logging.Handler):
    """Writes ``uav-marl: <message>`` to the current ``sys.stderr``."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            sys.stderr.write(f"uav-marl: {self.format(record)}\n")
            sys.stderr.flush()
        except Exception:  # logging's own policy: a failing handler reports, never raises
            self.handleError(record)


def install() -> logging.Logger:
    """Give the ``uav_marl`` logger its stderr handler (once) and return it."""
    logger = logging.getLogger(LOGGER_NAME)
    if not any(isinstance(h, StderrHandler) for h in logger.handlers):
        logger.addHandler(StderrHandler())
        logger.setLevel(logging.INFO)
        logger.propagate = False
    return logger


install()
