"""Processing: one pure driver per sensor type, QA/QC flags, and the pipeline.

Samples from the engine go in, frozen readings come out::

    processor = Processor(config.processing)
    for event in engine.receive_data(data, now):
        if isinstance(event, Sample):
            reading = processor.process(event, time.time())
            print(json.dumps(reading.to_json()))

Each sensor type has a module (``ec``, ``bar30``, ``ph``, ``do``, ``c_fluor``,
``aml``, ``tsys01``) with its reading class and its ``DRIVER``, named by its
entry in :mod:`jaiabot_sensors.catalog` (which holds its payload field,
units and ranges); :data:`DRIVERS` maps the ``Sensor`` value to it. Inputs
from other sensors follow one rule of age and precedence (:mod:`.inputs`). Derived quantities follow
§3.6 of the protocol reference, seawater ones through gsw (TEOS-10);
:mod:`.flags` lists what a flag means.
"""

from jaiabot_sensors.processing.aml import AMLReading
from jaiabot_sensors.processing.bar30 import Bar30Reading
from jaiabot_sensors.processing.c_fluor import CFluorReading
from jaiabot_sensors.processing.do import DOReading
from jaiabot_sensors.processing.driver import Driver, Inputs
from jaiabot_sensors.processing.ec import ECReading
from jaiabot_sensors.processing.ph import PHReading
from jaiabot_sensors.processing.pipeline import Processor, UnknownReading
from jaiabot_sensors.processing.qa import Hampel
from jaiabot_sensors.processing.reading import Reading
from jaiabot_sensors.processing.registry import DRIVERS, csv_header
from jaiabot_sensors.processing.settings import (
    DEFAULT_TEMPERATURE_SOURCES,
    ProcessingSettings,
)
from jaiabot_sensors.processing.tsys01 import TSYS01Reading

__all__ = [
    "DEFAULT_TEMPERATURE_SOURCES",
    "DRIVERS",
    "AMLReading",
    "Bar30Reading",
    "CFluorReading",
    "DOReading",
    "Driver",
    "ECReading",
    "Hampel",
    "Inputs",
    "PHReading",
    "ProcessingSettings",
    "Processor",
    "Reading",
    "TSYS01Reading",
    "UnknownReading",
    "csv_header",
]
