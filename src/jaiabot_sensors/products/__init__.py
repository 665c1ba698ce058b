"""Science data products made offline: casts, bins, series, export and plots.

They are made from a capture or a readings file, never on the bot's link
(``tests/test_layers.py`` checks that nothing on the bot imports them). The
QC that runs on the bot is :mod:`jaiabot_sensors.qc`; the merged record is
:mod:`jaiabot_sensors.record`. :mod:`.export` and :mod:`.plot` need the
``science`` extra (``pip install 'jaiabot-sensors[science]'``: xarray,
netCDF4, matplotlib, ioos_qc) and are imported only by the ``export`` and
``plot`` commands.
"""
