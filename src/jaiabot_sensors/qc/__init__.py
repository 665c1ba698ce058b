"""Quality control on the bot: QARTOD tests, their settings, and each reading's flags.

Runs beside the link on every reading (below ``processing``, which runs it);
nothing here imports the offline products.
"""
