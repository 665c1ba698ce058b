"""The fleet data path: every reading from every bot at the hub, with nothing lost (specs/fleet.md).

* :mod:`.topics`: the MQTT topic layout and the small messages of the
  protocol (acknowledgements, the bot's status), shared by both ends.
* :mod:`.identity`: who made a record: bot, session, sequence number.
* :mod:`.outbox`: the bot's durable journal (SQLite, WAL).
* :mod:`.publisher`: the bot's MQTT client, draining the outbox.
* :mod:`.hub`: the hub: its MQTT client, and the store that validates,
  de-duplicates and archives; :mod:`.archive` (its files, their recovery)
  and :mod:`.ledger` (what it holds of each bot, and ``hub status``).
"""
