"""jaiabot-sensors: the host side of the JaiaBot BIO payload sensor board link."""

from jaiabot_sensors._version import __version__

__all__ = ["__version__"]
