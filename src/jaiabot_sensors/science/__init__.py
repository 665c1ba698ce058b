"""Science data products: QARTOD QC, the merged CTD record, casts, export and plots.

:mod:`.qartod` and :mod:`.qc_config` are plain Python and run on the bot;
:mod:`.record` and :mod:`.casts` need only gsw (a core dependency);
:mod:`.export` and :mod:`.plot` need the ``science`` extra
(``pip install 'jaiabot-sensors[science]'``: xarray, netCDF4, matplotlib,
ioos_qc) and are imported only by the ``export`` and ``plot`` commands.
This package imports nothing itself, so that ``processing`` can use the QC
without pulling the rest in.
"""
