"""The library's logger: stdlib logging wrapped by structlog, silent by default.

The library never configures logging (specs/libraries.md §7): it logs key/values through
``logging.getLogger("jaiabot_sensors...")`` with a NullHandler, and the
application (our CLI, or the supervisor) decides where records go and how they
are rendered. Log per frame or per event, never per byte.
"""

from __future__ import annotations

import logging

import structlog

logging.getLogger("jaiabot_sensors").addHandler(logging.NullHandler())


def get_logger(name: str) -> structlog.stdlib.BoundLogger:
    """A structlog logger on top of the stdlib logger ``name``."""
    logger: structlog.stdlib.BoundLogger = structlog.wrap_logger(
        logging.getLogger(name),
        wrapper_class=structlog.stdlib.BoundLogger,
        processors=[
            structlog.contextvars.merge_contextvars,
            structlog.stdlib.filter_by_level,
            structlog.processors.format_exc_info,
            structlog.stdlib.render_to_log_kwargs,
        ],
    )
    return logger
