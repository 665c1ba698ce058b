"""``python -m jaiabot_sensors`` is the ``jaiabot-sensors`` command."""

from jaiabot_sensors._entry import main

main()
