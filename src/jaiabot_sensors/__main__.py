"""``python -m jaiabot_sensors`` is the ``jaiabot-sensors`` command."""

from jaiabot_sensors.cli import main

main()
